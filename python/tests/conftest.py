"""Shared fixtures: the repository, and robots trained by the `mirl` binary.

The tests run against whatever `import mirl` finds (the installed wheel).
Most need nothing else; some need a mirl checkout (its configs, the golden
trajectories, the `mirl` binary): those are marked `checkout` or take a
robot fixture. The checkout is $MIRL_REPO, or the repository these tests
sit in. Without one (the tests copied beside an installed wheel), those
tests are deselected and the summary says which; with MIRL_REPO set to
something that is not a checkout, the run stops.
"""

from __future__ import annotations

import functools
import os
import pathlib
import subprocess
import sys
from typing import Optional

import pytest


def is_checkout(path: pathlib.Path) -> bool:
    return (path / "configs" / "smoke.toml").is_file() and (path / "crates" / "mirl-cli").is_dir()


def find_checkout() -> Optional[pathlib.Path]:
    given = os.environ.get("MIRL_REPO")
    if given:
        path = pathlib.Path(given).resolve()
        if not is_checkout(path):
            raise pytest.UsageError(f"MIRL_REPO={given} is not a mirl checkout (no configs/smoke.toml, crates/mirl-cli)")
        return path
    beside = pathlib.Path(__file__).resolve().parents[2]
    return beside if is_checkout(beside) else None


#: The mirl checkout, or None when the tests run without one.
REPO = find_checkout()

#: The fixtures that train a robot with the binary in the checkout.
ROBOT_FIXTURES = {"smoke_robot", "set_robot"}


def pytest_configure(config):
    config.addinivalue_line("markers", "checkout: needs a mirl checkout (configs, golden files, the binary)")


def pytest_collection_modifyitems(config, items):
    if REPO is not None:
        return
    needs = [i for i in items if i.get_closest_marker("checkout") or ROBOT_FIXTURES & set(i.fixturenames)]
    if needs:
        config.hook.pytest_deselected(items=needs)
        items[:] = [i for i in items if i not in needs]
        config._mirl_deselected = [i.nodeid for i in needs]


def pytest_terminal_summary(terminalreporter, config):
    deselected = getattr(config, "_mirl_deselected", [])
    if deselected:
        terminalreporter.write_line(
            f"no mirl checkout (set MIRL_REPO to one): {len(deselected)} tests that need its configs, "
            "golden files or binary were deselected:"
        )
        for nodeid in deselected:
            terminalreporter.write_line(f"  {nodeid}")


@functools.lru_cache(maxsize=None)
def mirl_binary() -> pathlib.Path:
    """The `mirl` binary: $MIRL_BIN, or the checkout's release build (built
    once here, saying so, if $MIRL_BIN is not set)."""
    if os.environ.get("MIRL_BIN"):
        return pathlib.Path(os.environ["MIRL_BIN"])
    assert REPO is not None, "the mirl binary comes from a checkout (or MIRL_BIN)"
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    # Past pytest's capture: a first build takes minutes, and should say why.
    print(
        "\nconftest: building the mirl binary for the tests that train robots "
        "(cargo build --release -p mirl-cli; set MIRL_BIN to a built one to skip this)",
        file=sys.__stderr__,
        flush=True,
    )
    subprocess.run(["cargo", "build", "--quiet", "--locked", "--release", "-p", "mirl-cli"], cwd=REPO, check=True)
    return target / "release" / "mirl"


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
