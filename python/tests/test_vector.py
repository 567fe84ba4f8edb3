"""The native vector env against Gymnasium's SyncVectorEnv over the single env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

import mirl

SETTINGS = [
    pytest.param({}, id="pretraining-grid"),
    pytest.param({"observation": "egocentric", "weight_range": (-1.0, 1.0)}, id="drawn-weights-egocentric"),
    pytest.param({"weights": [0.6, 0.3, 0.1], "max_steps": 9, "capacity": 2}, id="fixed-task-short-episodes"),
]


def assert_same(native, sync, what):
    assert data_equivalence(native, sync), what


@pytest.mark.parametrize("kwargs", SETTINGS)
@pytest.mark.parametrize("copy", [True, False])
def test_the_native_vector_env_is_sync_vector_env_exactly(kwargs, copy):
    n = 6
    native = mirl.FruitPickingVector(n, copy=copy, **kwargs)
    sync = gym.vector.SyncVectorEnv([lambda: mirl.FruitPicking(**kwargs)] * n)
    assert native.single_observation_space == sync.single_observation_space
    assert native.observation_space == sync.observation_space
    assert native.action_space == sync.action_space
    assert native.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"]
    rng = np.random.default_rng(0)
    assert_same(native.reset(seed=11), sync.reset(seed=11), "reset(seed=11)")
    ends = 0
    for t in range(500):
        if t == 200:
            assert_same(native.reset(seed=[5, 1, 5, 2, 9, 0]), sync.reset(seed=[5, 1, 5, 2, 9, 0]), "a seed each")
        if t == 350:
            assert_same(native.reset(), sync.reset(), "an unseeded reset")
        actions = rng.integers(0, 5, size=n)
        a, b = native.step(actions), sync.step(actions)
        assert_same(a, b, f"step {t}")
        ends += int(np.sum(a[2] | a[3]))
    assert ends >= 20, "the walk crossed many episode ends (and so autoresets)"


def test_make_vec_builds_the_native_env_and_passes_keywords():
    envs = gym.make_vec(
        "mirl/FruitPicking-v0", num_envs=4, vectorization_mode="vector_entry_point", width=6, height=6
    )
    assert isinstance(envs, mirl.FruitPickingVector)
    obs, infos = envs.reset(seed=0)
    assert obs.shape == (4, 4 * 36 + 3) and obs.dtype == np.float32
    assert infos["pick"].tolist() == [-1] * 4 and infos["_pick"].all()
    ego = gym.make_vec("mirl/FruitPickingEgocentric-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert ego.single_observation_space.shape == (903,)


def test_copy_false_returns_the_live_read_only_buffer():
    envs = mirl.FruitPickingVector(3, copy=False)
    obs, _ = envs.reset(seed=1)
    kept = obs.copy()
    with pytest.raises(ValueError):
        obs[0, 0] = 5.0
    nxt, *_ = envs.step(np.array([4, 4, 4]))
    assert nxt is obs or np.shares_memory(nxt, obs)
    copying = mirl.FruitPickingVector(3)
    first, _ = copying.reset(seed=1)
    np.testing.assert_array_equal(first, kept)
    second, *_ = copying.step(np.array([4, 4, 4]))
    assert not np.shares_memory(first, second)


def test_actions_are_checked_before_any_copy_moves():
    envs = mirl.FruitPickingVector(3)
    obs, _ = envs.reset(seed=2)
    for bad, error, message in [
        (np.array([0, 1]), ValueError, "one action per copy"),
        (np.array([0, 7, 1]), ValueError, "action 7 is out of range"),
        (np.array([0, -1, 1]), ValueError, "action -1 is out of range"),
        (np.array([0.5, 1, 1]), TypeError, "integers 0-4"),
    ]:
        with pytest.raises(error, match=message):
            envs.step(bad)
    again, *_ = envs.step(np.array([1, 1, 1]))
    reference = mirl.FruitPickingVector(3)
    reference.reset(seed=2)
    np.testing.assert_array_equal(again, reference.step(np.array([1, 1, 1]))[0])


@pytest.mark.parametrize("kwargs", SETTINGS)
def test_same_step_autoreset_is_sync_vector_env_s_exactly(kwargs):
    # Issue 29: SAME_STEP could not be chosen from Python.
    n = 5
    mode = gym.vector.AutoresetMode.SAME_STEP
    native = mirl.FruitPickingVector(n, autoreset_mode=mode, **kwargs)
    sync = gym.vector.SyncVectorEnv([lambda: mirl.FruitPicking(**kwargs)] * n, autoreset_mode=mode)
    assert native.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == mode
    rng = np.random.default_rng(3)
    assert_same(native.reset(seed=4), sync.reset(seed=4), "reset(seed=4)")
    ends = 0
    for t in range(300):
        actions = rng.integers(0, 5, size=n)
        a, b = native.step(actions), sync.step(actions)
        assert_same(a, b, f"step {t}")
        if np.any(a[2] | a[3]):
            ends += 1
            assert set(a[4]) >= {"final_obs", "_final_obs", "final_info", "_final_info"}, a[4].keys()
    assert ends >= 5, "the walk crossed episode ends"
    with pytest.raises(ValueError, match="takes AutoresetMode.NEXT_STEP or AutoresetMode.SAME_STEP"):
        mirl.FruitPickingVector(2, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
