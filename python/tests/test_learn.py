"""A learner written with numpy alone learns a pre-training task through the
native vector env: a linear softmax policy and a linear critic (advantage
actor-critic), on the task "pick strawberries" (+1 a strawberry, -0.1 any
other fruit, descriptor one-hot). Everything is seeded: the numbers are the
same at every run on a machine."""

from __future__ import annotations

import numpy as np

import mirl

TASK = dict(width=5, height=5, fruits_per_type=2, weights=[1.0, -0.1, -0.1], descriptor=[1.0, 0.0, 0.0])


def mean_return(policy, seed=123, copies=32, steps=400):
    """Mean return of the episodes `policy` finishes in `steps` steps of `copies` copies."""
    envs = mirl.FruitPickingVector(copies, **TASK)
    obs, _ = envs.reset(seed=seed)
    rng = np.random.default_rng(1)
    total, resetting, returns = np.zeros(copies), np.zeros(copies, bool), []
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = envs.step(policy(obs, rng))
        total += reward * ~resetting  # a NEXT_STEP reset step is no step of an episode
        done = terminated | truncated
        returns.extend(total[done])
        total[done] = 0.0
        resetting = done
    return float(np.mean(returns)), len(returns)


def train(iterations=3000, copies=32, horizon=16, gamma=0.95, lr=3.0, value_lr=0.5):
    envs = mirl.FruitPickingVector(copies, copy=False, **TASK)
    d = envs.single_observation_space.shape[0]
    actor, actor_bias = np.zeros((d, 5)), np.zeros(5)
    critic, critic_bias = np.zeros(d), 0.0
    rng = np.random.default_rng(0)

    def probabilities(obs):
        z = obs @ actor + actor_bias
        z -= z.max(axis=1, keepdims=True)
        p = np.exp(z)
        return p / p.sum(axis=1, keepdims=True)

    def sample(obs, rng):
        p = probabilities(obs)
        return np.minimum((p.cumsum(axis=1) < rng.random((len(p), 1))).sum(axis=1), 4)

    obs, _ = envs.reset(seed=0)
    step_size = 1.0 / float(np.mean(np.sum(obs**2, axis=1)))
    resetting = np.zeros(copies, bool)
    for _ in range(iterations):
        seen, actions, rewards, live, ends = [], [], [], [], []
        for _ in range(horizon):
            a = sample(obs, rng)
            seen.append(obs.copy())
            actions.append(a)
            obs, reward, terminated, truncated, _ = envs.step(a)
            rewards.append(reward)
            live.append(~resetting)
            resetting = terminated | truncated
            ends.append(resetting)
        ret, returns = obs @ critic + critic_bias, np.zeros((horizon, copies))
        for t in reversed(range(horizon)):
            ret = rewards[t] + gamma * ret * ~ends[t]
            returns[t] = ret
        x = np.asarray(seen).reshape(horizon * copies, d)
        a = np.asarray(actions).ravel()
        mask = np.asarray(live).ravel()
        advantage = (returns.ravel() - (x @ critic + critic_bias)) * mask
        grad = -probabilities(x)
        grad[np.arange(len(a)), a] += 1.0
        grad *= advantage[:, None]
        n = mask.sum()
        actor += step_size * lr * x.T @ grad / n
        actor_bias += lr * grad.sum(axis=0) / n
        critic += step_size * value_lr * x.T @ advantage / n
        critic_bias += value_lr * advantage.sum() / n
    return sample


def test_a_numpy_actor_critic_learns_the_task_well_above_random():
    random_return, episodes = mean_return(lambda obs, rng: rng.integers(0, 5, size=len(obs)))
    learned_return, _ = mean_return(train())
    assert episodes > 200
    # Measured: random 0.33, learned 0.79 (1.5M env steps, ~3 s).
    # The best any robot can do on such episodes (200 of them, exactly planned).
    env = mirl.FruitPicking(**TASK)
    oracle = []
    for seed in range(200):
        env.reset(seed=seed)
        oracle.append(env.oracle()["value"])
    best = float(np.mean(oracle))
    assert learned_return > 2.0 * random_return and learned_return > random_return + 0.3, (
        f"random {random_return:.3f}, learned {learned_return:.3f}: {100 * learned_return / best:.1f} % "
        f"of the oracle's {best:.3f} (random {100 * random_return / best:.1f} %)"
    )
