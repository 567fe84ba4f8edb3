"""A CleanRL-style A2C on mirl's native vector env: one file, every
hyperparameter a flag, the loop in plain sight. Run by hand (needs torch):

    pip install ./python torch
    python python/examples/cleanrl_a2c.py --total-timesteps 2000000

The env is `gym.make_vec(..., vectorization_mode="vector_entry_point")`:
all copies step in one Rust call, with Gymnasium's NEXT_STEP autoreset (a
finished copy's next step is its reset: its transition is masked out of
the loss below). With `copy=False` the observations are the env's own
buffer, overwritten by the next step: the loop copies each into a tensor.
"""

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn

import mirl  # noqa: F401  (registers mirl/FruitPicking-v0)


def parse():
    p = argparse.ArgumentParser()
    p.add_argument("--env-id", default="mirl/FruitPicking-v0")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--num-steps", type=int, default=5)
    p.add_argument("--total-timesteps", type=int, default=2_000_000)
    p.add_argument("--learning-rate", type=float, default=7e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--vf-coef", type=float, default=0.5)
    p.add_argument("--max-grad-norm", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=0)
    return p.parse_args()


class Agent(nn.Module):
    def __init__(self, obs_len, actions):
        super().__init__()
        def mlp(out):
            return nn.Sequential(nn.Linear(obs_len, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, out))
        self.actor, self.critic = mlp(actions), mlp(1)

    def act(self, x):
        dist = torch.distributions.Categorical(logits=self.actor(x))
        a = dist.sample()
        return a, dist.log_prob(a), dist.entropy(), self.critic(x).squeeze(-1)


def main():
    args = parse()
    torch.manual_seed(args.seed)
    envs = gym.make_vec(args.env_id, num_envs=args.num_envs, vectorization_mode="vector_entry_point", copy=False)
    n, obs_len = args.num_envs, envs.single_observation_space.shape[0]
    agent = Agent(obs_len, envs.single_action_space.n)
    optimizer = torch.optim.RMSprop(agent.parameters(), lr=args.learning_rate, alpha=0.99, eps=1e-5)

    rew_buf, done_buf, live_buf = (torch.zeros((args.num_steps, n)) for _ in range(3))

    obs, _ = envs.reset(seed=args.seed)
    resetting = np.zeros(n, dtype=bool)
    episode_return, returns = np.zeros(n), []
    start, steps = time.perf_counter(), 0
    while steps < args.total_timesteps:
        logps, ents, vals = [], [], []
        for t in range(args.num_steps):
            # A copy: `obs` is the env's own buffer (copy=False), which the next
            # step overwrites, and the graph keeps its input for the backward pass.
            x = torch.tensor(obs)
            a, logp, ent, v = agent.act(x)
            logps.append(logp), ents.append(ent), vals.append(v)
            obs, reward, terminated, truncated, _ = envs.step(a.numpy())
            live_buf[t] = torch.as_tensor(~resetting, dtype=torch.float32)
            rew_buf[t] = torch.as_tensor(reward, dtype=torch.float32)
            done = terminated | truncated
            # Truncation bootstraps from the last observation's value, as SB3 does.
            if truncated.any():
                with torch.no_grad():
                    rew_buf[t] += args.gamma * torch.as_tensor(truncated, dtype=torch.float32) * \
                        agent.critic(torch.tensor(obs)).squeeze(-1)
            done_buf[t] = torch.as_tensor(done, dtype=torch.float32)
            episode_return += reward * ~resetting
            returns.extend(episode_return[done].tolist())
            episode_return[done] = 0.0
            resetting = done
            steps += n
        with torch.no_grad():
            ret = agent.critic(torch.tensor(obs)).squeeze(-1)
        targets = torch.zeros((args.num_steps, n))
        for t in reversed(range(args.num_steps)):
            ret = rew_buf[t] + args.gamma * ret * (1.0 - done_buf[t])
            targets[t] = ret
        logp, ent, val = torch.stack(logps), torch.stack(ents), torch.stack(vals)
        mask = live_buf
        adv = (targets - val).detach()
        count = mask.sum().clamp(min=1.0)
        policy_loss = -(adv * logp * mask).sum() / count
        value_loss = (((targets - val) ** 2) * mask).sum() / count
        loss = policy_loss + args.vf_coef * value_loss - args.ent_coef * (ent * mask).sum() / count
        optimizer.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
        optimizer.step()
        if steps % 100_000 < n * args.num_steps and returns:
            rate = steps / (time.perf_counter() - start)
            print(f"{steps:>9} steps  mean return (last 100 episodes) {np.mean(returns[-100:]):.3f}  {rate:.0f} steps/s")


if __name__ == "__main__":
    main()
