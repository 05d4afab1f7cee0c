"""The LeRobot versions this room's changes were tested with, and the one installed.

Each change here replaces a part of LeRobot 0.6.1 with one that gives the same result, checked by tests that
compare against LeRobot's own code of that version. Another LeRobot may have changed what a replaced part
does, so under another version LeRobot's own code runs: `install()` changes nothing and says so in one warning line.
"""

from __future__ import annotations

import functools
import logging

from gfvla_dataset.lerobot_version import TESTED_LEROBOT, installed_version

log = logging.getLogger("gfvla_conversion.lerobot_changes")

__all__ = ["TESTED_LEROBOT", "installed_version", "tested"]


@functools.cache
def tested() -> bool:
    """Whether the installed LeRobot is one the changes were tested with; warns once per process when not."""
    version = installed_version()
    if version in TESTED_LEROBOT:
        return True
    log.warning(
        "LeRobot %s: gfvla's speed-ups of LeRobot's writer are tested with %s only, so LeRobot's own code "
        "runs (same datasets, slower conversion)",
        version,
        ", ".join(TESTED_LEROBOT),
    )
    return False
