"""`Robot`: a mirl checkpoint (from `mirl pretrain`, `mirl teach`, a
study) acting on observations, from Python.

The network and its arithmetic are mirl's own, so a robot acts from Python
exactly as it does in `mirl eval` (python/tests checks it, action for
action). `Robot.evaluate` runs mirl's evaluation through the Python env.
"""

from __future__ import annotations

import json
import os
from typing import Optional, Sequence

import numpy as np

from . import _core
from .env import FruitPicking


class Robot:
    """A trained robot. Load one with `Robot.load(path)`."""

    def __init__(self, core: "_core.Robot"):
        self._core = core

    @classmethod
    def load(cls, path: str | os.PathLike, seed: int = 0) -> "Robot":
        """Loads the checkpoint at `path` (a `.safetensors` file mirl
        wrote); `seed` seeds the sampling of `act`. A missing file raises
        FileNotFoundError, one that is not a mirl checkpoint ValueError."""
        return cls(_core.Robot(os.fspath(path), seed))

    @property
    def world(self) -> dict:
        """The world it was trained in: `mirl.FruitPicking(**robot.world)`
        makes an env whose observations it takes."""
        return json.loads(self._core.world_json)

    @property
    def preferences(self) -> list:
        """Its config's user preferences (`tasks.preferences`)."""
        return list(self._core.preferences)

    @property
    def preference(self) -> Optional[list]:
        """The preference an `infer` session saved with it (told by
        default when acting), or None."""
        p = self._core.preference
        return None if p is None else list(p)

    @property
    def phase(self) -> str:
        """The phase that wrote it: `pretrain`, `finetune`, `baseline`, ..."""
        return self._core.phase

    @property
    def env_steps(self) -> int:
        """Environment steps of that phase."""
        return self._core.env_steps

    @property
    def observation_len(self) -> int:
        """The length of the observations it takes."""
        return self._core.observation_len

    @property
    def config_toml(self) -> str:
        """The whole config of the run that trained it."""
        return self._core.config_toml

    def _batch(self, obs) -> tuple:
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim == 1:
            return obs[None, :], True
        if obs.ndim == 2:
            return obs, False
        raise ValueError(
            f"obs has shape {obs.shape}; give one observation ({self.observation_len},) "
            f"or a batch (n, {self.observation_len})"
        )

    @staticmethod
    def _w(w) -> Optional[list]:
        return None if w is None else [float(v) for v in np.asarray(w, dtype=np.float64).ravel()]

    def act(self, obs, w: Optional[Sequence[float]] = None, greedy: bool = False):
        """The action for one observation (an int) or for a batch (an int64
        array). `greedy` takes the most probable action, else it samples
        its policy. `w` tells it a preference: the observation's descriptor
        (its last K entries) is replaced by `w` (a robot pre-trained for
        any preference acts for it); by default it keeps the observation's,
        or the preference an `infer` session saved."""
        batch, single = self._batch(obs)
        actions = self._core.act_batch(np.ascontiguousarray(batch), self._w(w), bool(greedy))
        return int(actions[0]) if single else actions

    def policy(self, obs, w: Optional[Sequence[float]] = None):
        """(logits, values) of a batch of observations (or of one)."""
        batch, single = self._batch(obs)
        logits, values = self._core.evaluate_batch(np.ascontiguousarray(batch), self._w(w))
        return (logits[0], float(values[0])) if single else (logits, values)

    def evaluate(
        self,
        episodes: int = 100,
        seed: int = 0,
        greedy: bool = False,
        tasks: str = "personalisation",
    ) -> dict:
        """Runs it for `episodes` episodes in the Python env and reports
        what it did: mean return, picks per type, the collected
        distribution, and the oracle's mean return on the same episodes.
        `tasks`: `personalisation` (the config's preferences, descriptor
        zero) or `pretraining` (a one-hot task per episode). The episodes
        and the sampling are `mirl eval --seed SEED`'s with one env copy
        (`a2c.copies = 1` in its config): the numbers are the same (its
        sampling stream is its own, apart from `act`'s)."""
        if tasks not in ("personalisation", "pretraining"):
            raise ValueError(f"tasks {tasks!r}: use 'personalisation' or 'pretraining'")
        if episodes < 1:
            raise ValueError(f"episodes is {episodes}; evaluate at least one")
        personalisation = tasks == "personalisation"
        if personalisation:
            told = self.preference or [0.0] * len(self.preferences)
            env = FruitPicking(**self.world, weights=self.preferences, descriptor=told)
        else:
            env = FruitPicking(**self.world)
        k = len(env.fruit_types)
        env_seed = _core.eval_env_seed(seed, personalisation, bool(greedy))
        returns, picks, oracle = [], np.zeros(k, dtype=np.int64), []
        self._core.start_evaluation(env_seed)
        obs, _ = env.reset(seed=env_seed)
        for _ in range(episodes):
            plan = env.oracle()
            oracle.append(plan["value"])
            total, done = 0.0, False
            while not done:
                action = self._core.act_batch(obs[None, :], None, bool(greedy), True)[0]
                obs, reward, terminated, truncated, info = env.step(action)
                total += reward
                done = terminated or truncated
            returns.append(total)
            picks += info["picks"]
            obs, _ = env.reset()
        n_picks = int(picks.sum())
        return {
            "episodes": episodes,
            "mean_return": float(np.mean(returns)),
            "picks_per_episode": n_picks / episodes,
            "picks": picks.tolist(),
            "distribution": (picks / n_picks).tolist() if n_picks else [0.0] * k,
            "oracle_mean_return": float(np.mean(oracle)),
            "returns": returns,
        }
