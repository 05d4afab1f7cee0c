"""lerobot_env_gfvla: the simulated dual-arm block world of gfvla (MuJoCo).

Importing the package registers the gymnasium id `lerobot_env_gfvla/GfvlaBlocks-v0`; when LeRobot is loaded
(its plugin discovery imports this package by distribution name) it also registers the `EnvConfig` subclass
`gfvla_blocks`. Import `lerobot_env_gfvla.configuration` to register it explicitly.
"""

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

__version__ = "0.1.0"


def _register_gym() -> None:
    import gymnasium as gym

    if "lerobot_env_gfvla/GfvlaBlocks-v0" not in gym.registry:
        gym.register(
            id="lerobot_env_gfvla/GfvlaBlocks-v0",
            entry_point="lerobot_env_gfvla.env:GfvlaBlocksEnv",
            max_episode_steps=300,
        )


_register_gym()
# LeRobot's import costs seconds: pull the EnvConfig in only when LeRobot itself is loading us (or is loaded),
# so `gfvla sim ...` stays fast.
if "lerobot" in sys.modules:
    from gfvla_data.errors import print_uncaught_user_errors_in_one_line  # noqa: E402
    from lerobot_env_gfvla import configuration  # noqa: F401,E402

    print_uncaught_user_errors_in_one_line()  # an env error ending lerobot-eval: its one line, no traceback


def require_mujoco():
    """Import MuJoCo, turning a broken rendering set-up (bad MUJOCO_GL, missing GL library) into one line."""
    from gfvla_data.errors import GfvlaError

    gl = os.environ.get("MUJOCO_GL", "")
    if gl and gl.lower() not in ("egl", "osmesa", "glfw", "cgl", "wgl"):
        raise GfvlaError(f"MUJOCO_GL={gl!r} is not a MuJoCo rendering backend; set MUJOCO_GL=egl (or osmesa)")
    try:
        import mujoco
    except Exception as exc:  # MuJoCo imports its GL backend eagerly; PyOpenGL fails in several ways
        raise GfvlaError(
            f"MuJoCo cannot load with MUJOCO_GL={gl!r} ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''}); install Mesa EGL (apt-get install libegl1) "
            "or OSMesa (apt-get install libosmesa6), or set MUJOCO_GL=egl"
        ) from None
    return mujoco
