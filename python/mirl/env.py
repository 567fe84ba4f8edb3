"""`FruitPicking`: the Fruit-Picking world as a `gymnasium.Env`.

The world itself is mirl's Rust one (`mirl-env`); this module only gives it
Gymnasium's shape. Every field of a mirl config's `[world]` table is a
keyword argument (None keeps the paper's value), and so is the task: the
pick rewards `weights` and the `descriptor` the robot sees.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import operator
import os
from typing import Any, Optional, Sequence, Tuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _core

#: The world's fields, in the order of a config's `[world]` table.
WORLD_FIELDS = (
    "width",
    "height",
    "fruit_types",
    "fruits_per_type",
    "max_steps",
    "capacity",
    "step_reward",
    "target_pick_reward",
    "wrong_pick_reward",
    "walls",
    "observation",
)

#: The five actions, by index.
ACTIONS = ("up", "down", "left", "right", "pick")

#: The fruit types' colours in `rgb_array` frames, by type index (the
#: terminal's order: red, green, blue, yellow, magenta, cyan, then round again).
COLOURS = np.array(
    [[214, 39, 40], [44, 160, 44], [31, 119, 180], [230, 190, 30], [190, 60, 190], [23, 190, 207]],
    dtype=np.uint8,
)

#: Pixels per cell of an `rgb_array` frame.
CELL_PIXELS = 16


def rgb_frame(world: dict, layout: dict) -> np.ndarray:
    """The state as an image, (H * 16, W * 16, 3) uint8: light cells, dark
    walls, each fruit a disc of its type's colour, the robot a black ring."""
    c = CELL_PIXELS
    h, w = world["height"], world["width"]
    frame = np.full((h * c, w * c, 3), 245, dtype=np.uint8)
    frame[::c, :, :] = 220
    frame[:, ::c, :] = 220
    for x, y in world["walls"]:
        frame[y * c : (y + 1) * c, x * c : (x + 1) * c] = 60
    yy, xx = np.mgrid[0:c, 0:c]
    r2 = (yy - (c - 1) / 2) ** 2 + (xx - (c - 1) / 2) ** 2
    disc = r2 <= (c * 0.3) ** 2
    ring = (r2 <= (c * 0.48) ** 2) & (r2 >= (c * 0.36) ** 2)
    for (x, y), kind in layout["fruits"]:
        frame[y * c : (y + 1) * c, x * c : (x + 1) * c][disc] = COLOURS[kind % len(COLOURS)]
    x, y = layout["agent"]
    frame[y * c : (y + 1) * c, x * c : (x + 1) * c][ring] = 0
    return frame


# The world's fields by the kind of value each takes.
_WHOLE_FIELDS = ("width", "height", "fruits_per_type", "max_steps", "capacity")
_NUMBER_FIELDS = ("step_reward", "target_pick_reward", "wrong_pick_reward")
_LARGEST_WHOLE = 2**32 - 1


def _is_whole(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _check_field(name: str, value: Any) -> None:
    """A keyword's value of the right kind, or an error that names the
    keyword, what it takes and what it was given (mirl's own check then
    says what is out of range for the world as a whole)."""
    given = f"{name}={value!r}"
    if name in _WHOLE_FIELDS:
        if not _is_whole(value):
            raise TypeError(f"{given}: expected a whole number such as 8, got {type(value).__name__}")
        if not 0 <= value <= _LARGEST_WHOLE:
            raise ValueError(f"{given}: expected a whole number from 0 to {_LARGEST_WHOLE}, got {value}")
    elif name in _NUMBER_FIELDS:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
            raise TypeError(f"{given}: expected a number such as -0.1, got {type(value).__name__}")
    elif name == "observation" and not isinstance(value, str):
        raise TypeError(f"{given}: expected the name of a view, such as 'grid' or 'egocentric', got {type(value).__name__}")
    elif name == "walls":
        try:
            cells = list(value)
        except TypeError:
            raise TypeError(f"{given}: expected a list of (x, y) cells, got {type(value).__name__}") from None
        for cell in cells:
            pair = list(cell) if isinstance(cell, (list, tuple, np.ndarray)) else None
            if pair is None or len(pair) != 2 or not all(_is_whole(v) and v >= 0 for v in pair):
                raise ValueError(f"{given}: each wall is an (x, y) pair of whole numbers from 0, got {cell!r}")


def world_config(config: Optional[str | os.PathLike] = None, **fields: Any) -> dict:
    """The world as a dict of every field: the paper's defaults, then the
    `[world]` table of the mirl config file `config` if given, then
    `fields` (None means "keep"). Checked by mirl (a ValueError names the
    field at fault)."""
    world = json.loads(_core.DEFAULT_WORLD_JSON)
    if config is not None:
        world = json.loads(_core.config_world(os.fspath(config)))
    for name, value in fields.items():
        if name not in WORLD_FIELDS:
            raise TypeError(f"unknown world field {name!r}; the world's fields are {', '.join(WORLD_FIELDS)}")
        if value is None:
            continue
        _check_field(name, value)
        if name == "fruit_types":
            if isinstance(value, str):
                raise TypeError(f"fruit_types is a list of names, such as ['strawberry', 'apple'], not {value!r}")
            value = list(value)
        elif name == "walls":
            value = [[int(v) for v in cell] for cell in value]
        elif isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, float) and not np.isfinite(value):
            # JSON has no NaN or infinity: say here what mirl would say.
            raise ValueError(f"world.{name} is {value}, not a finite number; write an ordinary number such as -0.1")
        world[name] = value
    # Let mirl check it now, so that a mistake is reported where it was made.
    _core.check_world(json.dumps(world))
    return world


def task_arguments(
    weights: Optional[Sequence[float]],
    descriptor: Optional[Sequence[float]],
    weight_range: Optional[Tuple[float, float]],
) -> dict:
    """The task keyword arguments of `_core.Worlds`."""
    if weights is not None and weight_range is not None:
        raise ValueError("give either weights (one task) or weight_range (weights drawn per episode), not both")
    if descriptor is not None and weights is None:
        raise ValueError("a descriptor needs its task's weights: give weights=... too")
    if weights is not None:
        return {
            "tasks": "fixed",
            "weights": [float(w) for w in weights],
            "descriptor": None if descriptor is None else [float(d) for d in descriptor],
        }
    if weight_range is not None:
        low, high = weight_range
        return {"tasks": "any", "low": float(low), "high": float(high)}
    return {"tasks": "pretraining"}


def observation_space(worlds: "_core.Worlds") -> spaces.Box:
    """The Box of one observation: the planes in [0, 1], the descriptor
    (the last K entries) within the bounds of the tasks it can show."""
    d = worlds.observation_len
    k = len(worlds.fruit_types)
    lo, hi = worlds.descriptor_bounds
    low = np.zeros(d, dtype=np.float32)
    high = np.ones(d, dtype=np.float32)
    low[d - k :] = lo
    high[d - k :] = hi
    return spaces.Box(low=low, high=high, shape=(d,), dtype=np.float32)


#: The render modes of the single and the vector env.
RENDER_MODES = ["ansi", "rgb_array"]


def check_render_mode(render_mode: Optional[str]) -> None:
    """A ValueError unless `render_mode` is one of RENDER_MODES or None."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(
            f"render_mode {render_mode!r}: this env renders 'ansi' (text), 'rgb_array' (an image) or None"
        )


def plan_dict(plan: tuple) -> dict:
    """The oracle's `(value, picks, steps, terminated)` as a dict."""
    value, picks, steps, terminated = plan
    return {"value": value, "picks": picks, "steps": steps, "terminated": terminated}


def weights_list(weights: Optional[Sequence[float]]) -> Optional[list]:
    """Pick rewards as a list of floats (None stays None)."""
    return None if weights is None else [float(w) for w in weights]


def layout_json(options: Optional[dict]) -> Optional[str]:
    """The layout of `reset`'s options as JSON (None if not given)."""
    if options is None:
        return None
    if not isinstance(options, dict):
        raise TypeError(f"options must be a dict such as {{'layout': ...}}, not {type(options).__name__}")
    unknown = set(options) - {"layout"}
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; the one option is 'layout'")
    layout = options.get("layout")
    if layout is None:
        return None
    if isinstance(layout, str):
        return layout
    return json.dumps(_plain(layout))


def _plain(value: Any) -> Any:
    """`value` with tuples and numpy scalars and arrays made JSON's."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def check_seed(seed: Any) -> Optional[int]:
    """A reset seed: None or an integer in [0, 2**64)."""
    if seed is None:
        return None
    try:
        seed = operator.index(seed)
    except TypeError:
        raise TypeError(f"seed must be an integer or None, not {type(seed).__name__}") from None
    if not 0 <= seed < 2**64:
        raise ValueError(f"seed {seed} is not in [0, 2**64); give a non-negative integer below 2**64")
    return seed


class Saved:
    """Pickling and copies of an env whose state is in Rust (`_core`): the
    Rust state travels whole, as its bytes (every copy's world, RNG and
    episode; `_core.Worlds.state`), the Python attributes beside it, and
    the numpy views of its buffers (`_VIEWS`) are made again (`_views`);
    a restored env goes on bit for bit, and a pickle's size does not grow
    with the steps taken. A copy is a deep copy: one that shared the Rust
    state would move the original's robot when it stepped."""

    _VIEWS: Tuple[str, ...] = ()

    def __getstate__(self) -> dict:
        state = {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}
        state["_core"] = self._core.state()
        return state

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        core = _core.Worlds.from_state(state.pop("_core"))
        self.__dict__.update(state)
        self._adopt(core)

    def __deepcopy__(self, memo: dict):
        twin = type(self).__new__(type(self))
        memo[id(self)] = twin
        for name, value in self.__dict__.items():
            if name != "_core" and name not in self._VIEWS:
                twin.__dict__[name] = copy.deepcopy(value, memo)
        twin._adopt(self._core.duplicate())
        return twin

    def _adopt(self, core: "_core.Worlds") -> None:
        """Takes `core` as its Rust state (restored or duplicated): the
        views of its buffers, and closed if this env was."""
        self._core = core
        self._views()
        if getattr(self, "_closed", False):
            core.close()

    def __copy__(self):
        return copy.deepcopy(self)


class SpecFromWorld:
    """`spec.max_episode_steps` as the world's `max_steps`, where the env
    truncates by itself. It is not registered (a registered limit would
    make `gym.make` wrap the env in a `TimeLimit` of that many steps, and
    cut short an env made with `max_steps=100`); `gym.make` hands the env
    its spec, and the env fills the limit in from its own world."""

    _spec = None

    @property
    def spec(self):
        return self._spec

    @spec.setter
    def spec(self, spec) -> None:
        if spec is not None and spec.max_episode_steps is None:
            spec = dataclasses.replace(spec, max_episode_steps=self.world["max_steps"])
        self._spec = spec


class FruitPicking(SpecFromWorld, Saved, gym.Env):
    """The Fruit-Picking world of the MIRL paper (`docs/spec/fruit-picking.md`).

    A robot on a grid picks fruit of K types. Actions: `Discrete(5)` (0 up,
    1 down, 2 left, 3 right, 4 pick). Observations: float32 `Box`, the
    `grid` view (K+1 planes over the grid, then the task descriptor) or the
    `egocentric` one (a window centred on the robot). An episode ends when
    no fruit is left or the basket is full (`terminated`), or after
    `max_steps` (`truncated`): the env truncates by itself.

    The world: every field of a mirl config's `[world]` table is a keyword
    (`width`, `height`, `fruit_types`, `fruits_per_type`, `max_steps`,
    `capacity`, `step_reward`, `target_pick_reward`, `wrong_pick_reward`,
    `walls`, `observation`); None keeps the paper's value, and `config`
    reads them from a mirl TOML config first.

    The task: by default each episode draws one of the K pre-training tasks
    (+1 for the target type, -0.1 for the others, one-hot descriptor);
    `weights` fixes the reward of each type's pick (with `descriptor`, all
    zero unless given: the personalisation setting); `weight_range=(lo,
    hi)` draws the weights per episode and tells them as the descriptor.

    `render_mode`: `ansi` (the terminal's text) or `rgb_array` (an image,
    16 pixels a cell).

    Rewards are the world's float32 values as their shortest decimal (a
    pick worth 0.6 gives 0.6, not 0.6000000238418579); `oracle()`'s value
    is the sum of its episode's rewards read so.

    `info` has `pick` (the type picked in this step, -1 for none) and
    `picks` (fruits picked per type so far in the episode, int64 (K,));
    `mirl.FruitPickingMO` gives the vector reward of MO-Gymnasium.

    `reset(seed=s)` seeds the episodes (and the tasks they draw) exactly as
    copy 0 of mirl's VecEnv seeded s; `reset(options={"layout": {"agent":
    [x, y], "fruits": [[[x, y], type], ...]}})` starts from a layout.
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": 4}

    def __init__(
        self,
        *,
        width: Optional[int] = None,
        height: Optional[int] = None,
        fruit_types: Optional[Sequence[str]] = None,
        fruits_per_type: Optional[int] = None,
        max_steps: Optional[int] = None,
        capacity: Optional[int] = None,
        step_reward: Optional[float] = None,
        target_pick_reward: Optional[float] = None,
        wrong_pick_reward: Optional[float] = None,
        walls: Optional[Sequence[Tuple[int, int]]] = None,
        observation: Optional[str] = None,
        weights: Optional[Sequence[float]] = None,
        descriptor: Optional[Sequence[float]] = None,
        weight_range: Optional[Tuple[float, float]] = None,
        config: Optional[str | os.PathLike] = None,
        render_mode: Optional[str] = None,
    ):
        check_render_mode(render_mode)
        self.world = world_config(
            config,
            width=width,
            height=height,
            fruit_types=fruit_types,
            fruits_per_type=fruits_per_type,
            max_steps=max_steps,
            capacity=capacity,
            step_reward=step_reward,
            target_pick_reward=target_pick_reward,
            wrong_pick_reward=wrong_pick_reward,
            walls=walls,
            observation=observation,
        )
        task = task_arguments(weights, descriptor, weight_range)
        self._core = _core.Worlds(json.dumps(self.world), 1, "never", **task)
        self._views()
        self.render_mode = render_mode
        self.observation_space = observation_space(self._core)
        self.action_space = spaces.Discrete(len(ACTIONS))
        self._seeded = False

    _VIEWS = ("_obs", "_picks")

    def _views(self) -> None:
        """Views of the Rust world's buffers (made once, updated in place)."""
        self._obs = self._core.observations()[0]
        self._picks = self._core.picks()[0]

    @property
    def fruit_types(self) -> list:
        """The fruit types' names, in type-index order."""
        return self._core.fruit_types

    @property
    def task(self) -> Tuple[np.ndarray, np.ndarray]:
        """The running episode's (weights, descriptor)."""
        weights, descriptor = self._core.task(0)
        return np.asarray(weights, dtype=np.float32), np.asarray(descriptor, dtype=np.float32)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """A new episode: `seed` fixes its layout and the task drawn;
        `options={"layout": {...}}` starts from a layout of your own (see
        `layout()`). Returns (observation, info)."""
        if getattr(self, "_closed", False):
            raise RuntimeError("this env is closed; make a new one (or do not close it) to reset it")
        seed = check_seed(seed)
        super().reset(seed=seed)
        layout = layout_json(options)
        if seed is None and not self._seeded:
            # Never seeded: a seed from Gymnasium's generator (from the OS).
            seed = int(self.np_random.integers(2**63))
        self._core.reset([seed], layout)
        self._seeded = True
        return self._obs.copy(), {"pick": -1, "picks": self._picks.copy()}

    def step(self, action):
        """One step: `action` is 0-4 (up, down, left, right, pick; see
        `ACTIONS`). Returns (observation, reward, terminated, truncated,
        info), info's `pick` the type picked (-1 for none) and `picks` the
        fruits picked this episode per type. Refuses a bool (True is not an
        action) and a step after `close()` (both checked in Rust)."""
        return self._core.step_gym(action)

    def close(self):
        """Closes the env: stepping it again raises RuntimeError."""
        self._closed = True
        self._core.close()
        super().close()

    def render(self):
        if self.render_mode == "ansi":
            return self._core.render(0)
        if self.render_mode == "rgb_array":
            return rgb_frame(self.world, self.layout())
        return None

    def layout(self) -> dict:
        """The state now: the robot's cell and every fruit left, as
        `{"agent": [x, y], "fruits": [[[x, y], type], ...]}` (what
        `reset(options={"layout": ...})` takes)."""
        return json.loads(self._core.layout(0))

    def oracle(
        self, weights: Optional[Sequence[float]] = None, beam_width: Optional[int] = None
    ) -> dict:
        """The best any robot can do in this episode, planned exactly from
        its start (call it right after `reset`): `value` (the optimal
        return), `picks` (indices into the layout's fruits, in order),
        `steps`, `terminated`. `weights` plans for other pick rewards than
        the episode's. Past the exact planner's reach (more than 16 fruits
        worth picking) it raises ValueError, unless `beam_width` is given:
        then the beam search over orders of picks of that width plans it
        (what `mirl eval` scores a set robot against there)."""
        return plan_dict(self._core.oracle(0, weights_list(weights), beam_width))


class EgocentricFruitPicking(FruitPicking):
    """`FruitPicking` with the egocentric view: what the robot sees is
    centred on it (registered as `mirl/FruitPickingEgocentric-v0`)."""

    def __init__(self, **kwargs: Any):
        kwargs.setdefault("observation", "egocentric")
        super().__init__(**kwargs)


def oracle(
    layout: dict, weights: Sequence[float], beam_width: Optional[int] = None, **world: Any
) -> dict:
    """The optimal plan of an episode of the world `world` (FruitPicking's
    keywords) from `layout`, with pick rewards `weights` (past the exact
    planner's reach, the beam search of `beam_width`, as
    `FruitPicking.oracle` says)."""
    config = world.pop("config", None)
    world_json = json.dumps(world_config(config, **world))
    layout = json.dumps(_plain(layout))
    return plan_dict(_core.oracle(world_json, weights_list(weights), layout, beam_width))
