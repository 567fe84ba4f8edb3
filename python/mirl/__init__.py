"""mirl from Python: the Fruit-Picking world of the MIRL paper as a
Gymnasium env (`mirl/FruitPicking-v0`, `mirl/FruitPickingEgocentric-v0`),
its native vector form, and mirl's trained robots.

    import gymnasium as gym, mirl
    env = gym.make("mirl/FruitPicking-v0")
    envs = gym.make_vec("mirl/FruitPicking-v0", num_envs=256,
                        vectorization_mode="vector_entry_point")
    robot = mirl.Robot.load("pretrain.safetensors")
    action = robot.act(obs)          # a set robot (--recipe distill): robot.act(env)
"""

from importlib.metadata import PackageNotFoundError, version

from gymnasium.envs.registration import register, registry

from .env import ACTIONS, WORLD_FIELDS, EgocentricFruitPicking, FruitPicking, oracle, world_config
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
    "FruitPicking",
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
