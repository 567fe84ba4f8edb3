"""Stable-Baselines3's A2C on mirl/FruitPicking-v0, and the robot measured
against the oracle. Run by hand (torch is a large install):

    pip install ./python stable-baselines3
    python python/examples/sb3_a2c.py --steps 1000000

It trains on the pre-training tasks (a one-hot task per episode, told to
the robot) in SB3's own DummyVecEnv of 16 copies (SB3's A2C defaults), then
runs the trained policy for 200 episodes and reports its mean return, the
oracle's on the same episodes, and the target share of its picks.
"""

import argparse
import time

import gymnasium as gym
import numpy as np
from stable_baselines3 import A2C
from stable_baselines3.common.env_util import make_vec_env

import mirl


def evaluate(model, episodes, seed, observation):
    env = mirl.FruitPicking(observation=observation)
    returns, oracles, on_target, picks = [], [], 0, 0
    obs, _ = env.reset(seed=seed)
    for _ in range(episodes):
        oracles.append(env.oracle()["value"])
        target = int(np.argmax(env.task[1]))
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=False)
            obs, reward, terminated, truncated, info = env.step(int(action))
            total += reward
            done = terminated or truncated
        returns.append(total)
        on_target += int(info["picks"][target])
        picks += int(info["picks"].sum())
        obs, _ = env.reset()
    return np.mean(returns), np.mean(oracles), on_target / max(picks, 1), picks / episodes


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--observation", choices=["grid", "egocentric"], default="grid")
    parser.add_argument("--episodes", type=int, default=200)
    args = parser.parse_args()

    envs = make_vec_env("mirl/FruitPicking-v0", n_envs=16, seed=args.seed,
                        env_kwargs={"observation": args.observation})
    model = A2C("MlpPolicy", envs, seed=args.seed, device="cpu", verbose=0)
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    elapsed = time.perf_counter() - start
    mean, oracle, share, per_episode = evaluate(model, args.episodes, 10_000 + args.seed, args.observation)
    print(f"SB3 A2C, {args.steps} steps in {elapsed:.0f} s ({args.steps / elapsed:.0f} steps/s), "
          f"{args.observation} view")
    print(f"mean return {mean:.3f} over {args.episodes} episodes; the oracle's {oracle:.3f} "
          f"({100 * mean / oracle:.1f} % of it); {per_episode:.2f} picks an episode, "
          f"{100 * share:.1f} % of them the target type")


if __name__ == "__main__":
    gym.logger.min_level = 40
    main()
