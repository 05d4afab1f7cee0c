"""GF-VLA as a LeRobot policy plugin (`--policy.type=gfvla`).

Importing the package registers the config with LeRobot and the processor steps with its registry (LeRobot imports
every installed `lerobot_policy_*` distribution), and makes the changes of `lerobot_changes` (faster dataset reads
for every policy `lerobot-train` runs here, the same samples); the model itself loads when LeRobot asks for it.
A gfvla error that ends the program (a plan too long for the model, say) prints as its one line.
"""

from gfvla_data.errors import print_uncaught_user_errors_in_one_line
from lerobot_policy_gfvla import lerobot_changes, processor_gfvla  # noqa: F401  (registers GfvlaByteTokenizerStep)
from lerobot_policy_gfvla.configuration_gfvla import GfvlaConfig

lerobot_changes.install()
print_uncaught_user_errors_in_one_line()

__all__ = ["GfvlaConfig"]
