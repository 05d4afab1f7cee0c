"""lerobot_env_gfvla: the simulated dual-arm block world of gfvla (MuJoCo).

Importing the package registers the LeRobot `EnvConfig` subclass `gfvla_blocks` and the gymnasium id
`lerobot_env_gfvla/GfvlaBlocks-v0`. LeRobot imports it by itself (plugin discovery by distribution name).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

__version__ = "0.1.0"
