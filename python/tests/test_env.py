"""The single env: Gymnasium's checker, the spec's golden trajectories, its keywords."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mirl

from conftest import REPO


def golden_files():
    """The golden trajectories of the checkout (none without one: the test
    that replays them is then deselected)."""
    if REPO is None:
        return []
    golden = REPO / "crates" / "mirl-env" / "tests" / "golden"
    return [golden / name for name in ("trajectories.jsonl", "trajectories-egocentric.jsonl")]


@pytest.mark.parametrize("env_id", ["mirl/FruitPicking-v0", "mirl/FruitPickingEgocentric-v0"])
@pytest.mark.parametrize("render_mode", [None, "ansi", "rgb_array"])
def test_check_env_passes_without_a_warning(env_id, render_mode):
    env = gym.make(env_id, render_mode=render_mode)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_the_registered_variants_differ_in_their_view():
    grid = gym.make("mirl/FruitPicking-v0")
    ego = gym.make("mirl/FruitPickingEgocentric-v0")
    # 8 x 8 grid: 4 planes of 64 cells + 3 descriptor entries; egocentric: 4 planes of 15 x 15 + 3.
    assert grid.observation_space.shape == (259,)
    assert ego.observation_space.shape == (903,)
    assert grid.observation_space.dtype == np.float32
    assert grid.action_space == gym.spaces.Discrete(5)


def golden_cases():
    for path in golden_files():
        for line in path.read_text().splitlines():
            case = json.loads(line)
            yield pytest.param(case, id=f"{path.name.split('.')[0]}-{case['name']}")


def nonzero(obs):
    return np.flatnonzero(obs).tolist()


@pytest.mark.checkout
@pytest.mark.parametrize("case", list(golden_cases()))
def test_every_golden_trajectory_replays_step_for_step(case):
    env = mirl.FruitPicking(**case["config"], weights=case["task"]["w"], descriptor=case["task"]["d"])
    obs, info = env.reset(seed=0, options={"layout": case["layout"]})
    assert nonzero(obs) == case["initial_obs_nonzero"]
    assert info["pick"] == -1 and info["picks"].tolist() == [0] * len(case["task"]["w"])
    picks = np.zeros(len(case["task"]["w"]), dtype=np.int64)
    for t, step in enumerate(case["steps"]):
        obs, reward, terminated, truncated, info = env.step(step["action"])
        where = f"{case['name']} step {t}"
        assert reward == pytest.approx(step["reward"], abs=1e-6), where
        assert (terminated, truncated) == (step["terminated"], step["truncated"]), where
        assert info["pick"] == (-1 if step["picked"] is None else step["picked"]), where
        if step["picked"] is not None:
            picks[step["picked"]] += 1
        assert info["picks"].tolist() == picks.tolist(), where
        assert env.layout()["agent"] == step["agent"], where
        assert nonzero(obs) == step["obs_nonzero"], where


def test_a_seed_fixes_the_episode_and_the_tasks_it_draws():
    a, b = mirl.FruitPicking(), mirl.FruitPicking()
    first, _ = a.reset(seed=42)
    b.reset(seed=7)
    for _ in range(30):
        b.step(4)
    again, _ = b.reset(seed=42)
    np.testing.assert_array_equal(first, again)
    # Unseeded resets then continue both streams alike, tasks included.
    for _ in range(20):
        x, _ = a.reset()
        y, _ = b.reset()
        np.testing.assert_array_equal(x, y)
        assert a.task[0].tolist() == b.task[0].tolist()
    # Over those episodes each of the three pre-training tasks came up.
    seen = set()
    for _ in range(30):
        a.reset()
        seen.add(tuple(a.task[1].tolist()))
    assert seen == {(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)}


def test_world_fields_and_the_task_are_keywords():
    env = mirl.FruitPicking(
        width=5,
        height=4,
        fruit_types=["cherry", "plum"],
        fruits_per_type=2,
        max_steps=7,
        walls=[(2, 0), (2, 1)],
        weights=[0.5, -1.0],
        descriptor=[0.25, 0.75],
    )
    obs, _ = env.reset(seed=3)
    # 3 planes of 20 cells, then the descriptor.
    assert obs.shape == (62,) and obs[-2:].tolist() == [0.25, 0.75]
    assert env.task[0].tolist() == [0.5, -1.0]
    assert env.world["walls"] == [[2, 0], [2, 1]] and env.fruit_types == ["cherry", "plum"]
    for t in range(7):
        _, _, terminated, truncated, _ = env.step(0)
    assert truncated and not terminated, "max_steps = 7 truncates at the seventh step"
    # Weights drawn per episode and told as the descriptor.
    drawn = mirl.FruitPicking(weight_range=(-0.5, 0.5))
    obs, _ = drawn.reset(seed=1)
    w, d = drawn.task
    assert np.all(np.abs(w) <= 0.5) and w.tolist() == d.tolist() == obs[-3:].tolist()
    assert drawn.observation_space.low[-1] == -0.5 and drawn.observation_space.high[-1] == 1.0


def test_a_mirl_config_file_gives_the_world(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text('[world]\nwidth = 6\nheight = 5\nobservation = "egocentric"\n')
    env = mirl.FruitPicking(config=config, height=3)
    assert (env.world["width"], env.world["height"], env.world["observation"]) == (6, 3, "egocentric")
    assert env.observation_space.shape == (4 * 11 * 5 + 3,)


def test_the_ansi_render_and_the_layout_show_the_state():
    env = mirl.FruitPicking(render_mode="ansi")
    env.reset(seed=5)
    layout = env.layout()
    text = env.render()
    rows = text.splitlines()[:8]
    assert "@" in rows[layout["agent"][1]] and sum(row.count("@") for row in rows) == 1
    assert len(layout["fruits"]) == 9
    # The same layout through reset's option gives the same observation.
    first = env.reset(seed=5)[0]
    again = mirl.FruitPicking().reset(options={"layout": layout})[0]
    np.testing.assert_array_equal(first[:-3], again[:-3])


def test_the_rgb_frame_draws_the_robot_fruits_and_walls():
    env = mirl.FruitPicking(width=4, height=3, fruits_per_type=1, walls=[(3, 2)], render_mode="rgb_array")
    env.reset(options={"layout": {"agent": [1, 1], "fruits": [[[0, 0], 0], [[2, 1], 2]]}})
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    centre = lambda x, y: frame[y * 16 + 8, x * 16 + 8].tolist()  # noqa: E731
    assert centre(0, 0) == mirl.env.COLOURS[0].tolist()  # the strawberry, red
    assert centre(2, 1) == mirl.env.COLOURS[2].tolist()  # the blueberry, blue
    assert centre(3, 2) == [60, 60, 60]  # the wall
    assert frame[1 * 16 + 8, 1 * 16 + 1].tolist() == [0, 0, 0]  # the robot's ring
    env.step(2)  # left, to the empty (0, 1)
    assert env.render()[1 * 16 + 8, 0 * 16 + 1].tolist() == [0, 0, 0]


def test_the_oracle_plans_the_episode_from_its_start():
    env = mirl.FruitPicking(weights=[0.6, 0.3, 0.1])
    env.reset(options={"layout": {"agent": [0, 0], "fruits": [[[1, 0], 0], [[7, 7], 2], [[0, 3], 1]]}})
    plan = env.oracle()
    # All three fit in 50 steps (e.g. right, pick; 1 left + 3 down, pick;
    # 7 right + 4 down, pick: 19 steps), so the best is all of them.
    assert plan["value"] == pytest.approx(1.0)
    assert sorted(plan["picks"]) == [0, 1, 2]
    # Only the strawberry, when the others cost.
    assert env.oracle(weights=[1.0, -1.0, -1.0])["picks"] == [0]
    assert plan == mirl.oracle(env.layout(), [0.6, 0.3, 0.1])
    env.step(3)
    with pytest.raises(ValueError, match="right after reset"):
        env.oracle()


def test_rewards_and_the_oracle_read_as_written_not_as_float32_widened():
    layout = {"agent": [0, 0], "fruits": [[[1, 0], 0], [[2, 0], 0], [[3, 0], 1]]}
    env = mirl.FruitPicking(weights=[0.6, 0.3, 0.1])
    env.reset(options={"layout": layout})
    plan = env.oracle()
    rewards = [env.step(a)[1] for a in (3, 4, 3, 4, 3, 4)]
    # float(np.float32(0.6)) is 0.6000000238418579: the env gives 0.6.
    assert rewards == [0.0, 0.6, 0.0, 0.6, 0.0, 0.3]
    assert all(type(r) is float for r in rewards)
    # All three fruits, then no fruit is left; the value is the sum of
    # the rewards as Python reads them (not 1.5000000298...).
    assert sorted(plan["picks"]) == [0, 1, 2] and plan["terminated"]
    assert plan["value"] == 0.6 + 0.6 + 0.3 == sum(rewards)
    assert mirl.oracle(layout, [0.6, 0.3, 0.1])["value"] == plan["value"]
    # A step reward: the world sums a step's reward in float32, and the
    # env gives that sum's shortest decimal (0.6 - 0.01 is 0.59000003 there).
    env = mirl.FruitPicking(weights=[0.6, 0.3, 0.1], step_reward=-0.01)
    env.reset(options={"layout": layout})
    plan = env.oracle()
    rewards = [env.step(a)[1] for a in (3, 4, 3, 4, 3, 4)]
    assert rewards[0] == -0.01 and rewards[5] == float(str(np.float32(0.3) + np.float32(-0.01)))
    assert rewards[1] == float(str(np.float32(0.6) + np.float32(-0.01))) == 0.59000003
    assert plan["value"] == pytest.approx(sum(rewards), abs=1e-12)


@pytest.mark.parametrize("max_steps", [None, 100])
def test_the_spec_names_the_episode_limit_and_no_time_limit_cuts_it(max_steps):
    kwargs = {} if max_steps is None else {"max_steps": max_steps}
    limit = max_steps or 50
    env = gym.make("mirl/FruitPicking-v0", **kwargs)
    assert env.spec.max_episode_steps == limit
    # The env truncates by itself: nothing wraps it at a registered 50.
    for remade in (env, gym.make(env.spec)):
        remade.reset(seed=0)
        steps, truncated = 0, False
        while not truncated:
            _, _, terminated, truncated, _ = remade.step(0)  # up: never ends it early
            assert not terminated
            steps += 1
        assert steps == limit, f"truncated after {steps} steps, not {limit}"
    vec = gym.make_vec("mirl/FruitPicking-v0", num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
    assert vec.spec.max_episode_steps == limit
    assert mirl.FruitPicking(**kwargs).spec is None, "made directly, there is no spec (as in Gymnasium)"
