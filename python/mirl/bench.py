"""`python -m mirl.bench`: how fast the world steps from Python.

Measures, each `--repeats` times for `--seconds` (median, min, max):
- the single env (`mirl.FruitPicking.step`, reset when an episode ends);
- the native vector env (`mirl.FruitPickingVector`) with 1, 16, 256 and
  1,024 copies, returning copies of the observations (Gymnasium's default)
  and the read-only buffer itself (`copy=False`);
- `gymnasium.vector.SyncVectorEnv` over the single env, the baseline a
  user would try first;
- mirl's own Rust loop (`mirl bench env`), so that what the Python call
  costs per step is the difference.
Actions are drawn beforehand, so that drawing them is not timed.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time

import gymnasium as gym
import numpy as np

from . import _core
from .env import FruitPicking, world_config
from .vector import FruitPickingVector


def _timed(seconds: float, body) -> float:
    """Steps per second of `body` (which returns the steps it took), run for `seconds`."""
    steps = 0
    start = time.perf_counter()
    while True:
        steps += body()
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return steps / elapsed


def _summary(runs: list) -> dict:
    return {"median": statistics.median(runs), "min": min(runs), "max": max(runs), "repeats": runs}


def single_env(observation: str, seconds: float, repeats: int) -> dict:
    env = FruitPicking(observation=observation)
    env.reset(seed=0)
    actions = np.random.default_rng(1).integers(0, 5, size=1 << 16).tolist()

    def body():
        step, reset = env.step, env.reset
        for a in actions:
            _, _, terminated, truncated, _ = step(a)
            if terminated or truncated:
                reset()
        return len(actions)

    return _summary([_timed(seconds, body) for _ in range(repeats)])


def _vector_body(envs, copies: int):
    rng = np.random.default_rng(1)
    batches = [rng.integers(0, 5, size=copies) for _ in range(64)]
    rounds = max(1, (1 << 16) // copies)

    def body():
        step = envs.step
        for i in range(rounds):
            step(batches[i & 63])
        return rounds * copies

    return body


def native_vector(observation: str, copies: int, copy: bool, seconds: float, repeats: int) -> dict:
    envs = FruitPickingVector(copies, copy=copy, observation=observation)
    envs.reset(seed=0)
    body = _vector_body(envs, copies)
    return _summary([_timed(seconds, body) for _ in range(repeats)])


def sync_vector(observation: str, copies: int, seconds: float, repeats: int) -> dict:
    envs = gym.vector.SyncVectorEnv([lambda: FruitPicking(observation=observation)] * copies)
    envs.reset(seed=0)
    body = _vector_body(envs, copies)
    return _summary([_timed(seconds, body) for _ in range(repeats)])


def run(observation: str, copies: list, seconds: float, repeats: int, progress=None) -> dict:
    say = progress or (lambda _: None)
    report = {
        "bench": "python",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "gymnasium": gym.__version__,
        "machine": platform.machine(),
        "observation": observation,
        "seconds_per_repeat": seconds,
    }
    say("single env")
    report["single"] = single_env(observation, seconds, repeats)
    report["native"], report["native_no_copy"], report["sync"] = {}, {}, {}
    for n in copies:
        say(f"native vector env, {n} copies")
        report["native"][n] = native_vector(observation, n, True, seconds, repeats)
        report["native_no_copy"][n] = native_vector(observation, n, False, seconds, repeats)
        say(f"SyncVectorEnv, {n} copies")
        report["sync"][n] = sync_vector(observation, n, seconds, repeats)
    say("Rust alone (mirl bench env)")
    world = json.dumps(world_config(observation=observation))
    rust = json.loads(_core.rust_env_bench(world, max(copies), seconds, repeats))
    single_key = "single_egocentric" if observation == "egocentric" else "single_grid"
    report["rust_single"] = rust[single_key]
    if observation == "grid":
        report["rust_vec"] = {"copies": rust["vec_copies"], **rust["vec_grid"]}
    py, native = report["single"]["median"], rust[single_key]["median"]
    report["python_call_ns_per_step"] = 1e9 * (1.0 / py - 1.0 / native)
    return report


def table(report: dict) -> str:
    def rate(x):
        return f"{x / 1e6:.2f}M" if x >= 1e6 else f"{x / 1e3:.0f}k"

    def cell(s):
        return f"{rate(s['median'])} ({rate(s['min'])}-{rate(s['max'])})"

    lines = [
        f"mirl from Python {report['python']} (numpy {report['numpy']}, gymnasium {report['gymnasium']}), "
        f"{report['observation']} view, steps/s: median (min-max) of {len(report['single']['repeats'])} "
        f"x {report['seconds_per_repeat']} s",
        "",
        f"single env (FruitPicking.step): {cell(report['single'])}",
        f"Rust alone, one world:          {cell(report['rust_single'])}",
        f"Python's cost per step:         {report['python_call_ns_per_step']:.0f} ns",
        "",
        "| copies | native vector env | native, copy=False | SyncVectorEnv | native / Sync |",
        "|---:|---:|---:|---:|---:|",
    ]
    for n in report["native"]:
        native, fast, sync = report["native"][n], report["native_no_copy"][n], report["sync"][n]
        lines.append(
            f"| {n} | {cell(native)} | {cell(fast)} | {cell(sync)} | "
            f"{native['median'] / sync['median']:.0f}x |"
        )
    if "rust_vec" in report:
        lines.append("")
        lines.append(f"Rust alone, VecEnv of {report['rust_vec']['copies']}: {cell(report['rust_vec'])}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mirl.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="seconds per repeat (default 1)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats per measurement (default 3)")
    parser.add_argument("--copies", type=int, nargs="+", default=[1, 16, 256, 1024])
    parser.add_argument("--observation", choices=["grid", "egocentric"], default="grid")
    parser.add_argument("--json", metavar="PATH", help="also write the report as JSON")
    args = parser.parse_args(argv)
    if args.seconds <= 0 or args.repeats < 1 or any(n < 1 for n in args.copies):
        parser.error("--seconds must be positive, --repeats and every --copies at least 1")
    report = run(
        args.observation,
        args.copies,
        args.seconds,
        args.repeats,
        progress=lambda what: print(f"measuring {what} ...", file=sys.stderr, flush=True),
    )
    print(table(report))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
