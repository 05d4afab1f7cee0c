"""The LeRobot versions gfvla's changes to LeRobot's code were tested with, and the one installed.

Both rooms that change LeRobot's behaviour (the converter's `gfvla_conversion.lerobot_changes`, the policy
plugin's `lerobot_policy_gfvla.lerobot_changes`) replace parts of LeRobot 0.6.1 with parts that give the same
result, checked against that version's own code; under another version each room leaves LeRobot's code alone.
"""

from __future__ import annotations

import functools
from importlib import metadata

TESTED_LEROBOT = ("0.6.1",)


@functools.cache
def installed_version() -> str:
    try:
        return metadata.version("lerobot")
    except metadata.PackageNotFoundError:
        return "(not installed)"
