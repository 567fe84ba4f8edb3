"""mirl from Python: the Fruit-Picking world of the MIRL paper as a
Gymnasium env (`mirl/FruitPicking-v0`, `mirl/FruitPickingEgocentric-v0`),
its native vector form, and mirl's trained robots.

    import gymnasium as gym, mirl
    env = gym.make("mirl/FruitPicking-v0")
    envs = gym.make_vec("mirl/FruitPicking-v0", num_envs=256,
                        vectorization_mode="vector_entry_point")
    robot = mirl.Robot.load("pretrain.safetensors")
    action = robot.act(obs)          # a set robot (--recipe distill): robot.act(env)

With MO-Gymnasium, `mirl/FruitPickingMO-v0` (and
`mirl/FruitPickingEgocentricMO-v0`) give a vector reward, one entry per
fruit type (`mirl.mo`).
"""

from importlib.metadata import PackageNotFoundError, version

from gymnasium.envs.registration import register, registry

from .env import ACTIONS, WORLD_FIELDS, EgocentricFruitPicking, FruitPicking, oracle, world_config
from .mo import EgocentricFruitPickingMO, FruitPickingMO
from .robot import Robot, SetRobot
from .vector import FruitPickingVector

try:
    __version__ = version("mirl")
except PackageNotFoundError:  # run from a checkout without installing
    __version__ = "0+unknown"

__all__ = [
    "ACTIONS",
    "WORLD_FIELDS",
    "EgocentricFruitPicking",
    "EgocentricFruitPickingMO",
    "FruitPicking",
    "FruitPickingMO",
    "FruitPickingVector",
    "Robot",
    "SetRobot",
    "oracle",
    "world_config",
]

for _id, _kwargs in (
    ("mirl/FruitPicking-v0", {}),
    ("mirl/FruitPickingEgocentric-v0", {"observation": "egocentric"}),
):
    if _id not in registry:
        register(
            id=_id,
            entry_point="mirl.env:FruitPicking",
            vector_entry_point="mirl.vector:FruitPickingVector",
            kwargs=_kwargs,
        )

# The vector reward is not Gymnasium's scalar one, so its env checker would
# warn at every step: as MO-Gymnasium's own `make` does, it is off.
for _id, _entry_point in (
    ("mirl/FruitPickingMO-v0", "mirl.mo:FruitPickingMO"),
    ("mirl/FruitPickingEgocentricMO-v0", "mirl.mo:EgocentricFruitPickingMO"),
):
    if _id not in registry:
        register(id=_id, entry_point=_entry_point, disable_env_checker=True)
