"""Robots from Python: a checkpoint of `mirl pretrain` acts as in `mirl eval`."""

from __future__ import annotations

import re

import numpy as np
import pytest

import mirl

from conftest import REPO, run_mirl


def one_copy_config(tmp_path):
    """configs/smoke.toml with one env copy: `mirl eval` then runs the
    episodes of a one-copy env, which the single Python env replays."""
    text = (REPO / "configs" / "smoke.toml").read_text()
    text, n = re.subn(r"(?m)^copies = 16$", "copies = 1", text)
    assert n == 1
    path = tmp_path / "one-copy.toml"
    path.write_text(text)
    return path


def eval_lines(report, fruit_types, per_task):
    """What `mirl eval` prints of `report`, from Robot.evaluate's numbers."""
    lines = [f"  mean return {report['mean_return']:.3f}, {report['picks_per_episode']:.2f} fruits an episode"]
    shares = ", ".join(f"{n} {100 * d:.1f} %" for n, d in zip(fruit_types, report["distribution"]))
    lines.append(f"  collected: {shares}")
    return lines


@pytest.mark.parametrize("tasks", ["pretraining", "personalisation"])
@pytest.mark.parametrize("greedy", [False, True])
def test_a_pretrained_robot_acts_from_python_as_in_mirl_eval(smoke_robot, tmp_path, tasks, greedy):
    config = one_copy_config(tmp_path)
    printed = run_mirl(
        "eval", "--model", str(smoke_robot), "--config", str(config), "--tasks", tasks,
        "--episodes", "40", "--seed", "4", *(["--greedy"] if greedy else []),
    )
    robot = mirl.Robot.load(smoke_robot)
    report = robot.evaluate(episodes=40, seed=4, greedy=greedy, tasks=tasks)
    expected = eval_lines(report, robot.world["fruit_types"], tasks == "pretraining")
    for line in expected:
        assert line in printed.splitlines(), f"{line!r} not in:\n{printed}"
    oracle = re.search(r"oracle \(the best return of each of these episodes\) (-?[\d.]+)", printed)
    assert oracle and float(oracle.group(1)) == pytest.approx(report["oracle_mean_return"], abs=5e-4)
    if not greedy:
        assert report["picks_per_episode"] > 1, "the robot does something, so the match means something"


def test_a_robot_loads_with_its_world_and_acts_on_one_or_many_observations(smoke_robot):
    robot = mirl.Robot.load(smoke_robot, seed=1)
    assert robot.phase == "pretrain" and robot.env_steps >= 40_000
    assert robot.observation_len == 259 and robot.preference is None
    # Exactly as written in its config, not float32 widened (0.6000000238...).
    assert robot.preferences == [0.6, 0.3, 0.1]
    env = mirl.FruitPicking(**robot.world)
    obs, _ = env.reset(seed=0)
    action = robot.act(obs, greedy=True)
    assert isinstance(action, int) and 0 <= action < 5
    batch = np.stack([obs, env.step(action)[0]])
    actions = robot.act(batch, greedy=True)
    assert actions.dtype == np.int64 and actions.shape == (2,) and actions[0] == action
    logits, values = robot.policy(batch)
    assert logits.shape == (2, 5) and values.shape == (2,)
    assert actions.tolist() == np.argmax(logits, axis=1).tolist()
    # Telling a preference replaces the descriptor: the same as writing it in.
    told = batch.copy()
    told[:, -3:] = [0.2, -0.5, 1.0]
    np.testing.assert_array_equal(robot.policy(batch, w=[0.2, -0.5, 1.0])[0], robot.policy(told)[0])
    # Sampling follows its seed.
    a = mirl.Robot.load(smoke_robot, seed=9)
    b = mirl.Robot.load(smoke_robot, seed=9)
    many = np.repeat(obs[None, :], 200, axis=0)
    assert a.act(many).tolist() == b.act(many).tolist()
    assert len(set(a.act(many).tolist())) > 1, "a trained-for-40k-steps policy still samples several actions"


def test_bad_checkpoints_and_observations_are_clear_errors(smoke_robot, tmp_path):
    with pytest.raises(FileNotFoundError, match="no-such.safetensors"):
        mirl.Robot.load(tmp_path / "no-such.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(ValueError, match="junk.safetensors"):
        mirl.Robot.load(junk)
    robot = mirl.Robot.load(smoke_robot)
    with pytest.raises(ValueError, match="observations have 903 entries but this robot takes 259"):
        robot.act(np.zeros(903, dtype=np.float32))
    with pytest.raises(ValueError, match="w has 2 entries but the world has 3 fruit types"):
        robot.act(np.zeros(259, dtype=np.float32), w=[1.0, 0.0])
    with pytest.raises(ValueError, match="give one observation"):
        robot.act(np.zeros((1, 1, 259), dtype=np.float32))
    with pytest.raises(ValueError, match="tasks 'held-out'"):
        robot.evaluate(tasks="held-out")


def told_percent(printed):
    found = re.search(r"told your --weights: ([\d.]+) % of the oracle's return", printed)
    assert found, printed
    return float(found.group(1))


def test_a_set_robot_loads_and_scores_from_python_as_in_mirl_eval(set_robot):
    robot = mirl.Robot.load(set_robot)
    assert isinstance(robot, mirl.SetRobot) and robot.recipe == "distill"
    assert robot.run_seed == 1 and robot.experience == 9000 and robot.preference is None
    assert robot.trained_on["width"] == [5, 5] and robot.trained_on["types"] == [3, 3]
    assert robot.outside(robot.world) == []
    # Its own world, and zero-shot in the larger one (12x12, walls, 4 types).
    large = mirl.world_config(REPO / "configs" / "personalise-large.toml")
    assert "width 12 (trained on 5 to 5)" in robot.outside(large)
    for weights, world, config in (
        ([0.5, 0.4, 0.3], None, []),
        ([0.5, 0.4, 0.3, -0.2], large, ["--config", "configs/personalise-large.toml"]),
    ):
        report = robot.evaluate(weights, episodes=30 if world is None else 10, seed=2, world=world)
        printed = run_mirl(
            "eval", "--model", str(set_robot), *config, "--seed", "2",
            "--weights", ",".join(map(str, weights)), "--episodes", str(report["episodes"]),
        )
        assert round(report["percent_of_oracle"], 1) == told_percent(printed)
        assert 50 < report["percent_of_oracle"] < 100, "a figure the match can miss"
        assert len(report["returns"]) == report["episodes"] and sum(report["picks"]) > 0
    # Acting with a rollout over its top 3 fruits: mirl eval --rollout's figure.
    robot.rollout = (3, 1)
    assert robot.rollout == (3, 1)
    weights = [0.5, 0.4, 0.3, -0.2]
    report = robot.evaluate(weights, episodes=10, seed=2, world=large)
    printed = run_mirl(
        "eval", "--model", str(set_robot), "--config", "configs/personalise-large.toml",
        "--seed", "2", "--weights", ",".join(map(str, weights)), "--episodes", "10",
        "--rollout", "3,1",
    )
    assert "its top 3 fruits" in printed
    assert round(report["percent_of_oracle"], 1) == told_percent(printed)
    robot.rollout = None
    assert robot.rollout is None
    with pytest.raises(ValueError, match="at least 1 candidate"):
        robot.rollout = (0, 1)


def test_a_set_robot_acts_on_one_env_or_many_and_names_what_it_needs(set_robot):
    robot = mirl.SetRobot.load(set_robot)
    vector = mirl.FruitPickingVector(num_envs=4, **robot.world, weights=[0.2, 1.0, -1.0],
                                     descriptor=[0.2, 1.0, -1.0])
    vector.reset(seed=5)
    actions = robot.act(vector)
    assert actions.dtype == np.int64 and actions.shape == (4,)
    for i, action in enumerate(actions.tolist()):
        one = mirl.FruitPicking(**robot.world, weights=[0.2, 1.0, -1.0], descriptor=[0.2, 1.0, -1.0])
        one.reset(seed=5 + i)
        assert robot.act(one) == action
        # Told another preference it may act otherwise, and telling it the
        # env's own descriptor is the same as the default.
        assert robot.act(one, w=[0.2, 1.0, -1.0]) == action
    with pytest.raises(TypeError, match="pass the mirl.FruitPicking"):
        robot.act(np.zeros(10, dtype=np.float32))
    with pytest.raises(ValueError, match="w has 2 entries but the world has 3 fruit types"):
        robot.act(one, w=[1.0, 0.0])
    with pytest.raises(ValueError, match="episodes is 0"):
        robot.evaluate([1.0, 0.0, 0.0], episodes=0)


def test_past_the_oracles_reach_the_beam_plans(tmp_path):
    env = mirl.FruitPicking(width=10, height=10, fruits_per_type=7, max_steps=60,
                            weights=[1.0, 0.5, 0.2], descriptor=[1.0, 0.5, 0.2])
    env.reset(seed=0)
    with pytest.raises(ValueError, match="fruits"):
        env.oracle()
    plan = env.oracle(beam_width=8)
    assert plan["value"] > 0 and len(plan["picks"]) > 0
    assert mirl.oracle(env.layout(), [1.0, 0.5, 0.2], beam_width=8, width=10, height=10,
                       fruits_per_type=7, max_steps=60)["value"] == plan["value"]
    with pytest.raises(ValueError, match="beam_width is 0"):
        env.oracle(beam_width=0)


def test_a_robot_says_what_it_is(smoke_robot):
    robot = mirl.Robot.load(smoke_robot)
    text = repr(robot)
    assert text.startswith("<mirl.Robot pretrain, ") and "env steps" in text and "259" in text, text
