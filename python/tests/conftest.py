"""Shared fixtures: the repository, and robots trained by the `mirl` binary."""

from __future__ import annotations

import functools
import os
import pathlib
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


@functools.lru_cache(maxsize=None)
def mirl_binary() -> pathlib.Path:
    """The `mirl` binary: $MIRL_BIN, or the workspace's debug build (built
    once here, saying so, if $MIRL_BIN is not set)."""
    if os.environ.get("MIRL_BIN"):
        return pathlib.Path(os.environ["MIRL_BIN"])
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    # Past pytest's capture: a first build takes minutes, and should say why.
    print(
        "\nconftest: building the mirl binary for the tests that train robots "
        "(cargo build -p mirl-cli; set MIRL_BIN to a built one to skip this)",
        file=sys.__stderr__,
        flush=True,
    )
    subprocess.run(["cargo", "build", "--quiet", "--locked", "-p", "mirl-cli"], cwd=REPO, check=True)
    return target / "debug" / "mirl"


def run_mirl(*args: str) -> str:
    """Runs `mirl ARGS` in the repository; its standard output (fails the test on an error)."""
    done = subprocess.run([str(mirl_binary()), *args], cwd=REPO, capture_output=True, text=True)
    assert done.returncode == 0, f"mirl {' '.join(args)} failed:\n{done.stderr}"
    return done.stdout


@pytest.fixture(scope="session")
def smoke_robot(tmp_path_factory) -> pathlib.Path:
    """A robot pre-trained by `mirl pretrain` on configs/smoke.toml (40k steps, seconds)."""
    out = tmp_path_factory.mktemp("smoke")
    run_mirl("pretrain", "--config", "configs/smoke.toml", "--seed", "3", "--out", str(out))
    return out / "pretrain.safetensors"


@pytest.fixture(scope="session")
def set_robot(tmp_path_factory) -> pathlib.Path:
    """A set robot distilled by `mirl pretrain --recipe distill` on
    configs/personalise-set-smoke.toml (a 5x5 world, seconds)."""
    out = tmp_path_factory.mktemp("set-smoke")
    run_mirl(
        "pretrain", "--recipe", "distill", "--config", "configs/personalise-set-smoke.toml",
        "--seed", "1", "--out", str(out),
    )
    return out / "pretrain.safetensors"
