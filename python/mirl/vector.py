"""`FruitPickingVector`: N copies of the world stepped in Rust, as a
Gymnasium 1.x `VectorEnv`.

One call steps every copy (mirl's `VecEnv`), so Python pays once per batch
instead of once per copy. It behaves exactly as `SyncVectorEnv` over
`FruitPicking` does for the same seeds (python/tests checks it): copy i is
reset with seed + i, a finished copy resets in its next step (Gymnasium's
default NEXT_STEP autoreset: that step ignores its action, gives reward 0
and the new episode's first observation), and infos are dicts of arrays
with their `_key` masks.

The observations live in one buffer that Rust updates in place. With
`copy=True` (Gymnasium's default) each step returns a copy of it; with
`copy=False` it returns the buffer itself, read-only, which the next step
overwrites: the fast path for loops that copy what they keep (as CleanRL's
do) anyway.
"""

from __future__ import annotations

import json
import os
from typing import Any, Optional, Sequence, Tuple

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _core
from .env import (
    ACTIONS,
    RENDER_MODES,
    Saved,
    SpecFromWorld,
    check_render_mode,
    check_seed,
    layout_json,
    observation_space,
    plan_dict,
    rgb_frame,
    task_arguments,
    weights_list,
    world_config,
)


class FruitPickingVector(SpecFromWorld, Saved, VectorEnv):
    """`num_envs` copies of `mirl.FruitPicking`, stepped together in Rust.

    Takes FruitPicking's keywords (the world's fields, the task, `config`),
    plus `copy` (see the module) and `autoreset_mode`: Gymnasium's
    NEXT_STEP (the default) or SAME_STEP (a finished copy restarts in the
    step that ended it: its observation is the new episode's first, and
    `infos["final_obs"]` / `infos["final_info"]` hold the ended one's last,
    as `SyncVectorEnv` gives them). `reset(seed=s)` seeds copy i with s + i
    (a list gives each copy its own seed); `options={"layout": ...}`
    starts every copy from that layout.
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": 4, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        copy: bool = True,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        weights: Optional[Sequence[float]] = None,
        descriptor: Optional[Sequence[float]] = None,
        weight_range: Optional[Tuple[float, float]] = None,
        config: Optional[str | os.PathLike] = None,
        render_mode: Optional[str] = None,
        **world: Any,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise TypeError(f"num_envs must be an integer, not {type(num_envs).__name__}")
        if num_envs < 1:
            raise ValueError(f"num_envs is {num_envs}; a vector env needs at least one copy")
        check_render_mode(render_mode)
        # The enum, its value ("SameStep") or its name in any case ("same_step").
        mode = next(
            (
                m
                for m in AutoresetMode
                if autoreset_mode in (m, m.value)
                or (isinstance(autoreset_mode, str) and autoreset_mode.upper() == m.name)
            ),
            None,
        )
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(
                f"autoreset_mode={autoreset_mode!r}: FruitPickingVector takes AutoresetMode.NEXT_STEP "
                "or AutoresetMode.SAME_STEP"
            )
        self.autoreset_mode = mode
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.world = world_config(config, **world)
        task = task_arguments(weights, descriptor, weight_range)
        self.num_envs = int(num_envs)
        rust_mode = "same-step" if mode == AutoresetMode.SAME_STEP else "next-step"
        self._core = _core.Worlds(json.dumps(self.world), self.num_envs, rust_mode, **task)
        self._views()
        self.copy = bool(copy)
        self.render_mode = render_mode
        self.single_observation_space = observation_space(self._core)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.single_action_space = spaces.Discrete(len(ACTIONS))
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._mask = np.ones(self.num_envs, dtype=np.bool_)
        self._mask.setflags(write=False)
        self._seeded = False

    _VIEWS = ("_obs", "_rewards", "_terminated", "_truncated", "_pick", "_picks", "_final_obs")

    def _views(self) -> None:
        """Views of the Rust `VecEnv`'s buffers (made once, read-only,
        updated in place)."""
        self._obs = self._core.observations()
        self._rewards = self._core.rewards()
        self._terminated = self._core.terminated()
        self._truncated = self._core.truncated()
        self._pick = self._core.pick()
        self._picks = self._core.picks()
        self._final_obs = self._core.final_observations()

    @property
    def fruit_types(self) -> list:
        """The fruit types' names, in type-index order."""
        return self._core.fruit_types

    def _infos(self) -> dict:
        return {"pick": self._pick.copy(), "_pick": self._mask, "picks": self._picks.copy(), "_picks": self._mask}

    def reset(self, *, seed: Optional[int | Sequence[Optional[int]]] = None, options: Optional[dict] = None):
        """Every copy starts a new episode: `seed` an int (copy i seeded
        seed + i), one seed (or None) per copy, or None. Returns
        (observations, infos)."""
        if getattr(self, "_closed", False):
            raise RuntimeError("this vector env is closed; make a new one to reset it")
        n = self.num_envs
        first = None
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (list, tuple)):
            if len(seed) != n:
                raise ValueError(f"{len(seed)} seeds for {n} copies: give one seed (or None) per copy")
            seeds = [check_seed(s) for s in seed]
        else:
            first = check_seed(seed)
            seeds = [check_seed(first + i) for i in range(n)]
        super().reset(seed=first)
        if not self._seeded:
            # Copies never seeded take a seed from Gymnasium's generator.
            draws = self.np_random.integers(2**63, size=n)
            seeds = [int(draws[i]) if s is None else s for i, s in enumerate(seeds)]
        self._core.reset(seeds, layout_json(options))
        self._seeded = True
        obs = self._obs.copy() if self.copy else self._obs
        return obs, self._infos()

    def step(self, actions):
        """One step of every copy: `actions` one integer 0-4 per copy.
        Returns (observations, rewards, terminations, truncations, infos);
        a finished copy restarts as `autoreset` says."""
        if getattr(self, "_closed", False):
            raise RuntimeError("this vector env is closed; make a new one to step again")
        actions = np.asarray(actions)
        if actions.dtype.kind not in "iu":
            # bool too: True is not an action.
            raise TypeError(f"actions must be integers 0-4 ({', '.join(ACTIONS)}), not {actions.dtype} values")
        if actions.shape != (self.num_envs,):
            raise ValueError(
                f"actions have shape {actions.shape}; give one action per copy, shape ({self.num_envs},)"
            )
        same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        # Same-step: a copy that ends is reset at once, so its episode's
        # picks are those before this step and this step's pick.
        before = self._picks.copy() if same_step else None
        actions = np.ascontiguousarray(actions, dtype=np.int64)
        self._core.step(actions)
        obs = self._obs.copy() if self.copy else self._obs
        infos = self._infos()
        if same_step:
            self._add_final(infos, before)
        return obs, self._rewards.copy(), self._terminated.copy(), self._truncated.copy(), infos

    def _add_final(self, infos: dict, before: np.ndarray) -> None:
        """Same-step autoreset: for each copy whose episode ended, its last
        observation and info (`final_obs`, `final_info`), and the new
        episode's info in `pick` and `picks`, as SyncVectorEnv gives them."""
        ended = self._terminated | self._truncated
        if not ended.any():
            return
        final_obs = np.full(self.num_envs, None, dtype=object)
        pick = np.zeros(self.num_envs, dtype=np.int64)
        picks = np.zeros_like(self._picks)
        for i in np.flatnonzero(ended):
            final_obs[i] = self._final_obs[i].copy()
            pick[i] = self._pick[i]
            picks[i] = before[i]
            if self._pick[i] >= 0:
                picks[i, self._pick[i]] += 1
            infos["pick"][i] = -1
            infos["picks"][i] = 0
        infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
        infos["final_info"] = {"pick": pick, "_pick": ended.copy(), "picks": picks, "_picks": ended.copy()}
        infos["_final_info"] = ended.copy()

    def close_extras(self, **kwargs):
        """Closes it: stepping or resetting again raises RuntimeError."""
        self._closed = True

    def render(self):
        if self.render_mode == "ansi":
            return tuple(self._core.render(i) for i in range(self.num_envs))
        if self.render_mode == "rgb_array":
            return tuple(rgb_frame(self.world, self.layout(i)) for i in range(self.num_envs))
        return None

    def layout(self, i: int) -> dict:
        """Copy i's state now (see `FruitPicking.layout`)."""
        return json.loads(self._core.layout(i))

    def oracle(self, i: int, weights: Optional[Sequence[float]] = None) -> dict:
        """The oracle of copy i's episode (see `FruitPicking.oracle`)."""
        return plan_dict(self._core.oracle(i, weights_list(weights)))
