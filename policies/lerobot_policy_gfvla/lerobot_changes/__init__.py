"""What this plugin changes in LeRobot's behaviour while training and evaluating, in one room.

LeRobot imports every installed `lerobot_policy_*` distribution when `lerobot-train` or `lerobot-eval` starts, so
what is installed here applies to every policy those commands run in this environment (ACT and diffusion too):

    dataset_reads   the frames a policy's delta timestamps ask for (an action chunk), read from the column held
                    in memory instead of through a new `datasets` column view per sample; the same tensors

Each change gives LeRobot's own result (its test compares against LeRobot's code) and is made only under a
LeRobot version it was tested with (`TESTED_LEROBOT`); under another, LeRobot's own code runs and one warning line
says so. `GFVLA_LEROBOT_CHANGES=0` in the environment keeps LeRobot's own code as well (for measuring).
"""

from __future__ import annotations

import logging
import os

from gfvla_dataset.lerobot_version import TESTED_LEROBOT, installed_version
from lerobot_policy_gfvla.lerobot_changes import dataset_reads

log = logging.getLogger(__name__)

__all__ = ["TESTED_LEROBOT", "install", "installed_version", "uninstall"]


def install() -> bool:
    """Make the changes (idempotent); False, with one warning line under an untested LeRobot, when none is made."""
    if os.environ.get("GFVLA_LEROBOT_CHANGES", "1") == "0":
        return False
    version = installed_version()
    if version not in TESTED_LEROBOT:
        log.warning(
            "LeRobot %s: gfvla's faster dataset reads are tested with LeRobot %s only, so LeRobot's own code "
            "runs (same samples, slower training on the CPU)",
            version,
            ", ".join(TESTED_LEROBOT),
        )
        return False
    dataset_reads.replace()
    return True


def uninstall() -> None:
    dataset_reads.restore()
