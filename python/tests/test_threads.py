"""Each class may be used from a thread other than the one that made it
(issue 29: a second thread raised a Rust PanicException, which `except
Exception` misses)."""

from __future__ import annotations

import threading

import numpy as np

import mirl


def in_a_thread(call):
    """`call()` run in a new thread: what it returned, or what it raised
    (any BaseException, so a panic fails the test instead of escaping)."""
    out = {}

    def run():
        try:
            out["value"] = call()
        except BaseException as e:  # noqa: BLE001 - a PanicException must be seen
            out["error"] = e

    t = threading.Thread(target=run)
    t.start()
    t.join()
    assert "error" not in out, f"{type(out.get('error')).__name__}: {out.get('error')}"
    return out["value"]


def test_an_env_made_in_one_thread_steps_in_another_as_it_would_in_its_own():
    env = mirl.FruitPicking()
    env.reset(seed=0)
    here = mirl.FruitPicking()
    here.reset(seed=0)
    for action in [0, 3, 3, 1, 4, 2]:
        theirs = in_a_thread(lambda: env.step(action))
        mine = here.step(action)
        np.testing.assert_array_equal(theirs[0], mine[0])
        assert theirs[1:4] == mine[1:4]


def test_the_vector_env_and_a_robot_work_from_another_thread(smoke_robot):
    envs = mirl.FruitPickingVector(3)
    envs.reset(seed=1)
    obs = in_a_thread(lambda: envs.step(np.array([0, 1, 4]))[0])
    assert obs.shape[0] == 3
    robot = mirl.Robot.load(smoke_robot, seed=2)
    actions = in_a_thread(lambda: robot.act(obs, greedy=True))
    assert actions.tolist() == robot.act(obs, greedy=True).tolist()


def test_two_threads_step_two_envs_at_once():
    envs = [mirl.FruitPicking() for _ in range(2)]
    results = [None, None]

    def run(i):
        envs[i].reset(seed=i)
        results[i] = [envs[i].step(a % 5)[1] for a in range(40)]

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(2):
        alone = mirl.FruitPicking()
        alone.reset(seed=i)
        assert results[i] == [alone.step(a % 5)[1] for a in range(40)]
