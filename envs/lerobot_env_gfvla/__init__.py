"""lerobot_env_gfvla: the simulated dual-arm block world of gfvla (MuJoCo).

Importing the package registers the gymnasium id `lerobot_env_gfvla/GfvlaBlocks-v0`; when LeRobot is loaded (its
plugin discovery imports this package by distribution name) it also registers the `EnvConfig` subclass
`gfvla_blocks`. Import `lerobot_env_gfvla.configuration` to register it explicitly.
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

__version__ = "0.1.0"


def _register_gym() -> None:
    import gymnasium as gym

    if "lerobot_env_gfvla/GfvlaBlocks-v0" not in gym.registry:
        gym.register(id="lerobot_env_gfvla/GfvlaBlocks-v0", entry_point="lerobot_env_gfvla.env:GfvlaBlocksEnv",
                     max_episode_steps=300)


_register_gym()
# LeRobot's import costs seconds: pull the EnvConfig in only when LeRobot itself is loading us (or is loaded), so
# `gfvla sim ...` stays fast.
if "lerobot" in sys.modules:
    from lerobot_env_gfvla import configuration  # noqa: F401,E402
