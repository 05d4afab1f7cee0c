"""GF-VLA as a LeRobot policy plugin (`--policy.type=gfvla`).

Importing the package registers the config with LeRobot and the processor steps with its registry (LeRobot imports
every installed `lerobot_policy_*` distribution); the model itself loads when LeRobot asks for it.
"""

from lerobot_policy_gfvla import processor_gfvla  # noqa: F401  (registers GfvlaByteTokenizerStep)
from lerobot_policy_gfvla.configuration_gfvla import GfvlaConfig

__all__ = ["GfvlaConfig"]
