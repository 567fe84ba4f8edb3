"""A robot against the optimum, as a figure (no notebook needed):

    pip install ./python matplotlib
    python python/examples/plot_oracle.py --model runs/x/seed-0/pretrain.safetensors --out oracle.png

For each of N episodes it plots the robot's return beside the oracle's (the
best any action sequence achieves in that episode), and the share of each
fruit type among the robot's picks and the oracle's. Without --model it
shows a random robot.
"""

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import mirl  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", help="a mirl checkpoint (default: a random robot)")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--greedy", action="store_true")
    p.add_argument("--out", default="oracle.png")
    args = p.parse_args()

    robot = mirl.Robot.load(args.model) if args.model else None
    world = robot.world if robot else {}
    weights = robot.preferences if robot else [0.6, 0.3, 0.1]
    env = mirl.FruitPicking(**world, weights=weights)
    k = len(env.fruit_types)
    rng = np.random.default_rng(args.seed)
    robot_returns, oracle_returns = [], []
    robot_picks, oracle_picks = np.zeros(k), np.zeros(k)
    obs, _ = env.reset(seed=args.seed)
    for _ in range(args.episodes):
        plan = env.oracle()
        layout = env.layout()
        oracle_returns.append(plan["value"])
        for i in plan["picks"]:
            oracle_picks[layout["fruits"][i][1]] += 1
        total, done = 0.0, False
        while not done:
            action = robot.act(obs, greedy=args.greedy) if robot else int(rng.integers(5))
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            done = terminated or truncated
        robot_returns.append(total)
        robot_picks += info["picks"]
        obs, _ = env.reset()

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [2, 1]})
    x = np.arange(args.episodes)
    left.bar(x, oracle_returns, color="#bbbbbb", label="oracle")
    left.bar(x, robot_returns, color="#d62728", width=0.5, label="robot")
    share = 100 * np.mean(robot_returns) / max(np.mean(oracle_returns), 1e-9)
    left.set(xlabel="episode", ylabel="return", title=f"robot {share:.1f} % of the oracle")
    left.legend()
    width = 0.4
    types = np.arange(k)
    right.bar(types - width / 2, 100 * robot_picks / max(robot_picks.sum(), 1), width, label="robot", color="#d62728")
    right.bar(types + width / 2, 100 * oracle_picks / max(oracle_picks.sum(), 1), width, label="oracle", color="#bbbbbb")
    right.set_xticks(types, env.fruit_types)
    right.set(ylabel="% of picks", title="what is picked")
    right.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}: robot mean return {np.mean(robot_returns):.3f}, oracle {np.mean(oracle_returns):.3f}")


if __name__ == "__main__":
    main()
