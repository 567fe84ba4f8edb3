"""Bad arguments raise ValueError or TypeError with mirl's message; nothing panics."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import mirl
from mirl import _core


def raises(error, match, call, *args, **kwargs):
    """`call` raises `error` (never a Rust panic, which is a BaseException) matching `match`."""
    try:
        call(*args, **kwargs)
    except BaseException as e:  # noqa: BLE001 - a PanicException must fail here, not escape
        assert type(e) is error or isinstance(e, error), f"{type(e).__name__}: {e}"
        assert not type(e).__name__.startswith("Panic")
        import re

        assert re.search(match, str(e)), str(e)
        return
    raise AssertionError(f"{call} accepted {args} {kwargs}")


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"width": 0}, ValueError, r"world.width and world.height must both be at least 1"),
        ({"width": "8"}, TypeError, r"width='8': expected a whole number such as 8, got str"),
        ({"width": -3}, ValueError, r"width=-3: expected a whole number from 0 to 4294967295, got -3"),
        # Issue 29: these named internal JSON ("expected u32 at line 1 column 116").
        ({"max_steps": -1}, ValueError, r"max_steps=-1: expected a whole number from 0"),
        ({"capacity": -1}, ValueError, r"capacity=-1: expected a whole number from 0"),
        ({"width": 8.5}, TypeError, r"width=8.5: expected a whole number such as 8, got float"),
        ({"step_reward": "x"}, TypeError, r"step_reward='x': expected a number such as -0.1, got str"),
        ({"walls": [(1,)]}, ValueError, r"walls=\[\(1,\)\]: each wall is an \(x, y\) pair of whole numbers from 0, got \(1,\)"),
        ({"max_steps": True}, TypeError, r"max_steps=True: expected a whole number"),
        ({"observation": 3}, TypeError, r"observation=3: expected the name of a view"),
        ({"fruit_types": []}, ValueError, r"world.fruit_types is empty"),
        ({"fruit_types": "apple"}, TypeError, r"list of names"),
        ({"fruit_types": ["a", "a"]}, ValueError, r"lists \"a\" twice"),
        ({"fruits_per_type": 40}, ValueError, r"has only 64 free cells; lower world.fruits_per_type"),
        ({"observation": "top-down"}, ValueError, r"unknown variant `top-down`"),
        ({"walls": [(9, 9)]}, ValueError, r"outside|lies outside|walls"),
        ({"capacity": 0}, ValueError, r"world.capacity is 0"),
        ({"step_reward": float("nan")}, ValueError, r"not a finite number|invalid"),
        ({"weights": [1.0, 2.0]}, ValueError, r"has 2 entries but the world has 3 fruit types"),
        ({"weights": [1.0, float("inf"), 0.0]}, ValueError, r"not a finite number"),
        ({"descriptor": [1.0, 0.0, 0.0]}, ValueError, r"needs its task's weights"),
        ({"weight_range": (1.0, -1.0)}, ValueError, r"is not a range"),
        ({"render_mode": "human"}, ValueError, r"renders 'ansi'"),
        ({"widht": 8}, TypeError, r"unexpected keyword argument 'widht'"),
    ],
)
def test_a_bad_keyword_names_the_field_and_the_fix(kwargs, error, match):
    raises(error, match, mirl.FruitPicking, **kwargs)


def test_bad_calls_to_a_running_env():
    env = mirl.FruitPicking(max_steps=2)
    env.reset(seed=0)
    raises(ValueError, r"action 9 is out of range; the world has 5 actions", env.step, 9)
    raises(ValueError, r"action -1 is out of range", env.step, -1)
    raises(TypeError, r"an action is an integer 0-4", env.step, 1.5)
    raises(TypeError, r"an action is an integer 0-4", env.step, "up")
    env.step(np.int64(0))
    env.step(np.array(0))
    raises(ValueError, r"the episode has ended .* call reset", env.step, 0)
    raises(ValueError, r"not in \[0, 2\*\*64\)", env.reset, seed=-1)
    raises(ValueError, r"not in \[0, 2\*\*64\)", env.reset, seed=2**64)
    raises(TypeError, r"seed must be an integer", env.reset, seed=1.5)
    raises(ValueError, r"unknown reset option", env.reset, options={"layuot": {}})
    raises(TypeError, r"options must be a dict", env.reset, options=[1])
    raises(ValueError, r"missing field `agent`", env.reset, options={"layout": {"fruits": []}})
    raises(ValueError, r"layout: the robot at \(8, 0\) lies outside the 8 x 8 grid",
           env.reset, options={"layout": {"agent": [8, 0], "fruits": []}})
    raises(ValueError, r"fruits 0 and 1 are both on cell",
           env.reset, options={"layout": {"agent": [0, 0], "fruits": [[[1, 1], 0], [[1, 1], 2]]}})
    raises(ValueError, r"fruit 0 has type 5", env.reset, options={"layout": {"agent": [0, 0], "fruits": [[[1, 1], 5]]}})
    raises(TypeError, r"invalid type", env.reset, options={"layout": {"agent": "corner", "fruits": []}})
    # After all that the env still works.
    env.reset(seed=0)
    env.step(4)


def test_bad_vector_env_arguments():
    raises(ValueError, r"at least one copy", mirl.FruitPickingVector, 0)
    raises(TypeError, r"num_envs must be an integer", mirl.FruitPickingVector, 2.0)
    envs = mirl.FruitPickingVector(2)
    raises(ValueError, r"2 seeds|1 seeds for 2 copies", envs.reset, seed=[1])
    raises(ValueError, r"shape \(2, 1\)", envs.step, np.zeros((2, 1), dtype=np.int64))


def test_the_core_refuses_what_python_would_not_catch():
    raises(ValueError, r"autoreset \"sideways\"", _core.Worlds, "{}", 1, "sideways", "pretraining")
    raises(ValueError, r"tasks = \"all\"", _core.Worlds, "{}", 1, "never", "all")
    raises(ValueError, r"a vectorised env needs at least one copy", _core.Worlds, "{}", 0, "never", "pretraining")
    raises(ValueError, r"world: expected value|world: EOF|world:", _core.Worlds, "{", 1, "never", "pretraining")
    worlds = _core.Worlds("{}", 2, "never", "pretraining")
    raises(ValueError, r"there is no copy 5", worlds.layout, 5)
    raises(ValueError, r"step_one is for a one-copy env", worlds.step_one, 0)
    raises(TypeError, r"", worlds.step, np.zeros(2, dtype=np.float32))
    strided = np.zeros(4, dtype=np.int64)[::2]
    raises(ValueError, r"contiguous", worlds.step, strided)


def test_a_bool_is_no_action_and_a_closed_env_refuses_to_step():
    # Issue 29: step(True) was taken as action 1, and a closed env stepped on.
    env = mirl.FruitPicking()
    env.reset(seed=0)
    raises(TypeError, r"action=True: an action is an integer 0-4", env.step, True)
    raises(TypeError, r"an action is an integer", env.step, np.bool_(False))
    env.step(1)
    env.close()
    raises(RuntimeError, r"this env is closed", env.step, 0)
    raises(RuntimeError, r"this env is closed", env.reset, seed=0)
    for copied in (copy.deepcopy(env), pickle.loads(pickle.dumps(env))):
        raises(RuntimeError, r"this env is closed", copied.step, 0)
    envs = mirl.FruitPickingVector(2)
    envs.reset(seed=0)
    raises(TypeError, r"actions must be integers", envs.step, np.array([True, False]))
    envs.close()
    raises(RuntimeError, r"vector env is closed", envs.step, np.array([0, 1]))


def test_the_package_has_a_version_and_says_it_is_typed():
    import importlib.resources
    import re

    assert re.match(r"\d+\.\d+", mirl.__version__), mirl.__version__
    assert importlib.resources.files("mirl").joinpath("py.typed").is_file()
