"""The multi-objective env: MO-Gymnasium's conventions, and its wrappers
giving back the scalar env (MO-Gymnasium is a test dependency; no torch)."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import mo_gymnasium as mo_gym
import numpy as np
import pytest
from mo_gymnasium.wrappers import LinearReward, MORecordEpisodeStatistics

import mirl


def test_the_vector_reward_is_one_per_type_and_zero_for_no_pick():
    env = mo_gym.make("mirl/FruitPickingMO-v0")
    unwrapped = env.unwrapped
    assert isinstance(unwrapped, mirl.FruitPickingMO)
    assert unwrapped.reward_space.shape == (3,) and unwrapped.reward_dim == 3
    assert unwrapped.reward_space.dtype == np.float32
    env.reset(options={"layout": {"agent": [0, 0], "fruits": [[[1, 0], 2], [[5, 5], 0], [[6, 6], 1]]}})
    _, reward, *_ = env.step(3)  # right, onto the blueberry: nothing picked
    # np.eye(3)[-1] would say "blueberry" here.
    assert reward.tolist() == [0.0, 0.0, 0.0] and reward.dtype == np.float32
    _, reward, _, _, info = env.step(4)
    assert reward.tolist() == [0.0, 0.0, 1.0] and info["pick"] == 2
    assert unwrapped.reward_space.contains(reward)
    _, reward, *_ = env.step(4)  # the cell is empty now
    assert reward.tolist() == [0.0, 0.0, 0.0]


def test_a_step_reward_is_an_objective_of_its_own_where_it_is_not_zero():
    env = mirl.FruitPickingMO(step_reward=-0.01)
    assert env.reward_dim == 4
    assert env.reward_space.low.tolist() == pytest.approx([0, 0, 0, -0.01])
    assert env.reward_space.high.tolist() == pytest.approx([1, 1, 1, -0.01])
    env.reset(seed=0)
    reward = env.step(0)[1]
    assert reward[:3].tolist() == [0.0, 0.0, 0.0] and reward[3] == np.float32(-0.01)


@pytest.mark.parametrize(
    "env_id, scalar, world, weight",
    [
        ("mirl/FruitPickingMO-v0", mirl.FruitPicking, {}, [0.6, 0.3, 0.1]),
        ("mirl/FruitPickingMO-v0", mirl.FruitPicking, {}, [1.0, -0.5, 0.25]),
        ("mirl/FruitPickingEgocentricMO-v0", mirl.EgocentricFruitPicking, {}, [0.6, 0.3, 0.1]),
        ("mirl/FruitPickingMO-v0", mirl.FruitPicking, {"step_reward": -0.01}, [0.6, 0.3, 0.1, 1.0]),
    ],
)
def test_linear_reward_over_the_mo_env_is_the_scalar_env(env_id, scalar, world, weight):
    mo = LinearReward(mo_gym.make(env_id, **world), weight=np.array(weight))
    one = scalar(weights=weight[:3], **world)
    rng = np.random.default_rng(7)
    a, _ = mo.reset(seed=11)
    b, _ = one.reset(seed=11)
    episodes = picked = 0
    for _ in range(2000):
        np.testing.assert_array_equal(a, b)
        action = int(rng.choice(5, p=[0.15, 0.15, 0.15, 0.15, 0.4]))
        a, ra, ta, ua, ia = mo.step(action)
        b, rb, tb, ub, ib = one.step(action)
        assert (ta, ua, ia["pick"]) == (tb, ub, ib["pick"])
        if world:
            # The world sums a step's reward in float32 and the wrapper in float64.
            assert ra == pytest.approx(rb, abs=1e-6)
        else:
            assert ra == rb, f"{ra} != {rb} after a pick of {ia['pick']}"
        picked += ia["pick"] >= 0
        if ta or ua:
            episodes += 1
            a, _ = mo.reset()
            b, _ = one.reset()
    assert episodes >= 5 and picked >= 20, "the comparison saw picks and episode ends"


def test_mo_gymnasium_s_episode_statistics_sum_the_vector():
    env = MORecordEpisodeStatistics(mo_gym.make("mirl/FruitPickingMO-v0"), gamma=1.0)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(int(rng.integers(5)))
        done = terminated or truncated
    assert info["episode"]["r"].tolist() == info["picks"].astype(np.float32).tolist()
    assert info["episode"]["l"] == 50


def test_the_mo_env_makes_without_warnings_and_copies_and_pickles():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("mirl/FruitPickingMO-v0")
        env.reset(seed=1)
        env.step(4)
    assert env.spec.max_episode_steps == 50
    original = env.unwrapped
    original.step(1)
    restored = pickle.loads(pickle.dumps(original))
    for action in (3, 4, 1, 4, 2, 4):
        x, y = original.step(action), restored.step(action)
        np.testing.assert_array_equal(x[0], y[0])
        np.testing.assert_array_equal(x[1], y[1])


def test_the_mo_env_has_no_task_and_plans_for_given_weights():
    with pytest.raises(TypeError, match="weights=...: the multi-objective env has no task"):
        mirl.FruitPickingMO(weights=[1, 0, 0])
    env = mirl.FruitPickingMO()
    obs, _ = env.reset(options={"layout": {"agent": [0, 0], "fruits": [[[1, 0], 0], [[2, 0], 1]]}})
    assert obs[-3:].tolist() == [0.0, 0.0, 0.0], "the descriptor shows no task"
    with pytest.raises(ValueError, match="give the weights"):
        env.oracle()
    assert env.oracle([1.0, -1.0, 0.0])["picks"] == [0]
