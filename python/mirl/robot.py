"""`Robot`: a mirl checkpoint (from `mirl pretrain`, `mirl teach`, a
study) acting on observations, from Python; `SetRobot`: a robot for any
preference that reads the world as entities, acting on the env itself.

The network and its arithmetic are mirl's own, so a robot acts from Python
exactly as it does in `mirl eval` (python/tests checks it, action for
action). `evaluate` runs mirl's evaluation through the Python env.
"""

from __future__ import annotations

import json
import os
import tempfile
from typing import Optional, Sequence, Union

import numpy as np

from . import _core
from .env import FruitPicking, world_config
from .vector import FruitPickingVector


def _load_from_bytes(data: bytes, load):
    """`load(path)` of a checkpoint held as `data` (mirl loads files): a
    temporary file, removed after."""
    handle, path = tempfile.mkstemp(suffix=".safetensors")
    try:
        with os.fdopen(handle, "wb") as f:
            f.write(data)
        return load(path)
    finally:
        os.unlink(path)


class Robot:
    """A trained robot. Load one with `Robot.load(path)`."""

    def __init__(self, core: "_core.Robot", checkpoint: Optional[bytes] = None, seed: int = 0):
        self._core = core
        # The checkpoint's bytes and the seed: what it pickles as.
        self._checkpoint = checkpoint
        self._seed = seed

    def __getstate__(self) -> dict:
        """It pickles as its checkpoint's bytes and seed (a restored robot's
        sampling starts again from the seed)."""
        if self._checkpoint is None:
            raise TypeError("this Robot was not loaded from a file (Robot.load), so it cannot pickle")
        return {"checkpoint": self._checkpoint, "seed": self._seed}

    def __setstate__(self, state: dict) -> None:
        self._checkpoint, self._seed = state["checkpoint"], state["seed"]
        self._core = _load_from_bytes(self._checkpoint, lambda p: _core.Robot(p, self._seed))

    def __repr__(self) -> str:
        return (
            f"<mirl.Robot {self.phase}, {self.env_steps} env steps, observation of "
            f"{self.observation_len}, preference {self.preference}>"
        )

    @classmethod
    def load(cls, path: str | os.PathLike, seed: int = 0) -> "Robot | SetRobot":
        """Loads the checkpoint at `path` (a `.safetensors` file mirl
        wrote); `seed` seeds the sampling of `act`. A robot for any
        preference that reads the world as entities (`mirl pretrain
        --recipe distill` or `ppo`) loads as a `SetRobot`, which acts on
        the env rather than on an observation. A missing file raises
        FileNotFoundError, one that is not a mirl checkpoint ValueError."""
        path = os.fspath(path)
        if _core.is_set_robot(path):
            return SetRobot.load(path)
        core = _core.Robot(path, seed)
        with open(path, "rb") as f:
            return cls(core, f.read(), seed)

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


class SetRobot:
    """A robot for any preference, in any world: it reads the world as
    entities (each fruit's offset, path distance and told worth, and the
    walls near it), so it is not tied to one world's size or number of
    types. It acts on an env (`mirl.FruitPicking` or
    `mirl.FruitPickingVector`), not on an observation vector. `Robot.load`
    returns one for a set robot's file."""

    def __init__(self, core: "_core.SetRobot", checkpoint: Optional[bytes] = None):
        self._core = core
        self._checkpoint = checkpoint

    @classmethod
    def load(cls, path: str | os.PathLike) -> "SetRobot":
        """Loads a set robot's file (`mirl pretrain --recipe distill|ppo`)."""
        path = os.fspath(path)
        core = _core.SetRobot(path)
        with open(path, "rb") as f:
            return cls(core, f.read())

    def __getstate__(self) -> dict:
        """It pickles as its file's bytes and its rollout setting."""
        if self._checkpoint is None:
            raise TypeError("this SetRobot was not loaded from a file (SetRobot.load), so it cannot pickle")
        return {"checkpoint": self._checkpoint, "rollout": self.rollout}

    def __setstate__(self, state: dict) -> None:
        self._checkpoint = state["checkpoint"]
        self._core = _load_from_bytes(self._checkpoint, _core.SetRobot)
        self.rollout = state["rollout"]

    @property
    def world(self) -> dict:
        """The world of the config it was made from: `mirl.FruitPicking(**robot.world)`."""
        return json.loads(self._core.world_json)

    @property
    def trained_on(self) -> dict:
        """The worlds it was trained on: each number's `[low, high]` range
        (`width`, `height`, `types`, `fruits_per_type`, `max_steps`) and
        whether some had `walls`."""
        return json.loads(self._core.trained_on_json)

    def outside(self, world: dict) -> list:
        """What of `world` (FruitPicking's keywords, as `robot.world`) lies
        outside the worlds it was trained on, one sentence each; empty for
        one of them. It still acts there (zero-shot)."""
        return list(self._core.outside(json.dumps(world_config(None, **world))))

    @property
    def recipe(self) -> str:
        """The recipe that made it: `distill`, `ppo` or `distill+ppo`."""
        return self._core.recipe

    @property
    def run_seed(self) -> int:
        """The recipe's seed."""
        return self._core.run_seed

    @property
    def experience(self) -> int:
        """The labelled states (distillation) or env steps (PPO) it learned from."""
        return self._core.experience

    @property
    def preference(self) -> Optional[list]:
        """The preference a `teach` session saved with it (told by default
        when acting), or None."""
        p = self._core.preference
        return None if p is None else list(p)

    @property
    def rollout(self) -> Optional[tuple]:
        """How it acts: None (alone, the default), or `(top, width)`: each
        step its `top` best-scored fruits are candidates, each valued by
        picking it first and going on greedily (`width` 0) or by a beam of
        `width` (`mirl eval --rollout TOP,WIDTH`; past the exact planner's
        reach `(3, 1)` earns 100.1 % of the beam search's plan against
        98.1 % alone). Set it to change how `act` and `evaluate` act."""
        return self._core.rollout

    @rollout.setter
    def rollout(self, value: Optional[Sequence[int]]) -> None:
        if value is not None:
            top, width = (int(v) for v in value)
            value = (top, width)
        self._core.rollout = value

    @property
    def beam_width(self) -> int:
        """The width of the beam search it is scored against past the exact planner's reach."""
        return self._core.beam_width

    @property
    def config_toml(self) -> str:
        """The whole config it was made from."""
        return self._core.config_toml

    def act(self, env: Union[FruitPicking, FruitPickingVector], w: Optional[Sequence[float]] = None):
        """Its action in `env` now: an int for a `FruitPicking`, an int64
        array (one per copy) for a `FruitPickingVector`. It takes the most
        likely action. `w` tells it the person's preference, one weight per
        type; by default the preference saved with it, else the env's
        descriptor."""
        worlds = getattr(env, "_core", None)
        if not isinstance(worlds, _core.Worlds):
            raise TypeError(
                f"a set robot acts on the env, not on {type(env).__name__}: pass the "
                "mirl.FruitPicking (or FruitPickingVector) itself, robot.act(env), since it "
                "reads the world's fruits, not an observation vector"
            )
        actions = self._core.act(worlds, Robot._w(w))
        return int(actions[0]) if isinstance(env, FruitPicking) else actions

    def evaluate(
        self,
        weights: Sequence[float],
        episodes: int = 20,
        seed: int = 0,
        world: Optional[dict] = None,
        told: Optional[Sequence[float]] = None,
    ) -> dict:
        """Runs it for `episodes` episodes of `world` (default: its own)
        in the Python env, scored under `weights`, against the oracle (past
        its reach, the beam search) on the same episodes: `percent_of_oracle`,
        `mean_return`, `oracle_mean_return`, `returns`, `picks`. It is told
        `told` (default: the preference saved with it, else the truth,
        `weights`). The episodes start from the layouts of `mirl eval
        --weights W --episodes N --seed S`, so the figure is its
        (python/tests checks it)."""
        if episodes < 1:
            raise ValueError(f"episodes is {episodes}; evaluate at least one")
        weights = [float(v) for v in weights]
        if told is None:
            told = self.preference if self.preference is not None else weights
        env = FruitPicking(**(world or self.world), weights=weights, descriptor=told)
        k = len(env.fruit_types)
        returns, oracle = [], []
        picks = np.zeros(k, dtype=np.int64)
        layouts = _core.set_eval_layouts(json.dumps(env.world), seed, episodes)
        for layout in layouts:
            env.reset(options={"layout": json.loads(layout)})
            oracle.append(env.oracle(beam_width=self.beam_width)["value"])
            total, done = 0.0, False
            while not done:
                _, reward, terminated, truncated, info = env.step(self.act(env, told))
                total += reward
                done = terminated or truncated
            returns.append(total)
            picks += info["picks"]
        best = float(np.sum(oracle))
        return {
            "episodes": episodes,
            "percent_of_oracle": 100.0 * float(np.sum(returns)) / best if best > 0 else float("nan"),
            "mean_return": float(np.mean(returns)),
            "oracle_mean_return": float(np.mean(oracle)),
            "returns": returns,
            "picks": picks.tolist(),
        }
