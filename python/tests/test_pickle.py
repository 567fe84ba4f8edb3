"""Envs pickle, deep-copy and copy, and a restored one goes on bit for bit
(issue 29: nothing pickled, and `copy.copy` shared the Rust state)."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

import mirl


def walk(env, actions, reset_every=None):
    """Steps `env` through `actions`, resetting (unseeded) when an episode
    ends: what each step returned."""
    out = []
    for a in actions:
        step = env.step(int(a))
        out.append(step)
        if step[2] or step[3]:
            out.append(env.reset())
    return out


def test_an_env_restored_from_a_pickle_or_a_copy_goes_on_bit_for_bit():
    rng = np.random.default_rng(0)
    env = mirl.FruitPicking(weight_range=(-1.0, 1.0), max_steps=12)
    env.reset(seed=7)
    walk(env, rng.integers(0, 5, 40))  # two unseeded resets in: the streams went on
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env), copy.copy(env)]
    before = env.layout()
    # A step of a copy leaves the original where it was.
    clones[2].step(4)
    assert env.layout() == before
    clones[2] = copy.copy(env)
    future = rng.integers(0, 5, 60)
    mine = walk(env, future)
    for clone in clones:
        assert data_equivalence(walk(clone, future), mine)
        np.testing.assert_array_equal(clone.task[0], env.task[0])


def test_a_vector_env_restored_from_a_pickle_goes_on_bit_for_bit():
    rng = np.random.default_rng(1)
    for mode in ("next_step", "same_step"):
        envs = mirl.FruitPickingVector(4, autoreset_mode=mode, max_steps=9)
        envs.reset(seed=3)
        for _ in range(25):
            envs.step(rng.integers(0, 5, 4))
        clone, deep = pickle.loads(pickle.dumps(envs)), copy.deepcopy(envs)
        for _ in range(30):
            actions = rng.integers(0, 5, 4)
            mine = envs.step(actions)
            assert data_equivalence(clone.step(actions), mine)
            assert data_equivalence(deep.step(actions), mine)


def test_a_pickle_does_not_grow_with_the_steps_taken_and_a_damaged_one_is_refused():
    env = mirl.FruitPicking()
    env.reset(seed=0)
    first = len(pickle.dumps(env))
    walk(env, np.random.default_rng(2).integers(0, 5, 5000))  # ~100 unseeded resets
    # The state is the world now, not the history (before: 5000 steps kept).
    assert len(pickle.dumps(env)) < first * 1.1, (first, len(pickle.dumps(env)))
    vec = mirl.FruitPickingVector(64)
    vec.reset(seed=0)
    small = len(pickle.dumps(vec))
    for _ in range(200):
        vec.step(np.zeros(64, dtype=np.int64))
    assert len(pickle.dumps(vec)) < small * 1.1
    state = env.__getstate__()
    damaged = dict(state, _core=state["_core"].replace(b'"steps":', b'"steps":1', 1))
    restored = mirl.FruitPicking.__new__(mirl.FruitPicking)
    with pytest.raises(ValueError, match="checksum does not match.*make the env afresh"):
        restored.__setstate__(damaged)
    with pytest.raises(ValueError, match="not a saved mirl env state"):
        restored.__setstate__(dict(state, _core=b"nonsense"))


def test_robots_pickle_as_their_checkpoints(smoke_robot, set_robot):
    robot = mirl.Robot.load(smoke_robot, seed=4)
    obs, _ = mirl.FruitPicking(**robot.world).reset(seed=0)
    back = pickle.loads(pickle.dumps(robot))
    np.testing.assert_array_equal(back.policy(obs)[0], robot.policy(obs)[0])
    fresh = mirl.Robot.load(smoke_robot, seed=4)
    many = np.repeat(obs[None, :], 50, axis=0)
    assert back.act(many).tolist() == fresh.act(many).tolist(), "its sampling starts again from its seed"
    sets = mirl.Robot.load(set_robot)
    sets.rollout = (2, 0)
    again = copy.deepcopy(sets)
    assert again.rollout == sets.rollout
    env = mirl.FruitPicking(**sets.world)
    env.reset(seed=1)
    assert again.act(env) == sets.act(env)
