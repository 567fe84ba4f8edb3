"""`FruitPickingMO`: the Fruit-Picking world with MO-Gymnasium's vector reward.

Multi-objective RL asks for one reward per objective and leaves the
weighing to the learner (morl-baselines' preference-conditioned ones) or to
a wrapper (MO-Gymnasium's `LinearReward`). Here the objectives are the fruit
types: a step's reward is a float32 vector with 1 at the type it picked
(all zero when it picked nothing), and, where the world's `step_reward` is
not zero, one more entry holding that step reward. `LinearReward(env,
weight=np.array([*w, 1.0]))` (or `w` alone with no step reward) is then
the scalar `FruitPicking(weights=w)`, observation for observation
(python/tests checks it).

The observation's task descriptor is all zero: the env shows no task, and a
preference-conditioned learner gives its preference itself.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np
from gymnasium import spaces

from .env import FruitPicking, world_config


class FruitPickingMO(FruitPicking):
    """`FruitPicking` with a vector reward (see the module): registered as
    `mirl/FruitPickingMO-v0` and, with the egocentric view,
    `mirl/FruitPickingEgocentricMO-v0`. Takes the world's keywords,
    `config` and `render_mode` (no task: the weighing is the learner's).

    `reward_space` is a float32 Box of `reward_dim` entries: K in [0, 1],
    then the step reward's (low = high = `step_reward`) where it is not
    zero. `info` is FruitPicking's (`pick`, `picks`).
    """

    def __init__(self, *, config=None, render_mode: Optional[str] = None, **world: Any):
        for task_keyword in ("weights", "descriptor", "weight_range"):
            if task_keyword in world:
                raise TypeError(
                    f"{task_keyword}=...: the multi-objective env has no task; weigh its vector reward "
                    "with mo_gymnasium.wrappers.LinearReward, or use mirl.FruitPicking for one task"
                )
        k = len(world_config(config, **world)["fruit_types"])
        super().__init__(config=config, render_mode=render_mode, weights=[0.0] * k, **world)
        step_reward = float(np.float32(self.world["step_reward"]))
        low, high = np.zeros(k, dtype=np.float32), np.ones(k, dtype=np.float32)
        if step_reward != 0.0:
            low = np.append(low, np.float32(step_reward))
            high = np.append(high, np.float32(step_reward))
        self.reward_space = spaces.Box(low=low, high=high, dtype=np.float32)
        self.reward_dim = int(low.shape[0])
        # The step reward's entry, if it has one (None: only the types').
        self._step_reward = np.float32(step_reward) if step_reward != 0.0 else None

    def step(self, action):
        """FruitPicking's step with the vector reward (see the module)."""
        obs, _, terminated, truncated, info = super().step(action)
        reward = np.zeros(self.reward_dim, dtype=np.float32)
        if info["pick"] >= 0:
            reward[info["pick"]] = 1.0
        if self._step_reward is not None:
            reward[-1] = self._step_reward
        return obs, reward, terminated, truncated, info

    def oracle(self, weights: Optional[Sequence[float]] = None, beam_width: Optional[int] = None) -> dict:
        """The best return in this episode under pick rewards `weights`
        (one per type; the world's step reward as it is): see
        `FruitPicking.oracle`. `weights` is required: the env has no task."""
        if weights is None:
            raise ValueError("the multi-objective env has no task of its own: give the weights to plan for")
        return super().oracle(weights, beam_width)


class EgocentricFruitPickingMO(FruitPickingMO):
    """`FruitPickingMO` with the egocentric view (`mirl/FruitPickingEgocentricMO-v0`)."""

    def __init__(self, **kwargs: Any):
        kwargs.setdefault("observation", "egocentric")
        super().__init__(**kwargs)
