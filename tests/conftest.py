"""Shared test configuration."""

from __future__ import annotations

import os
from pathlib import Path

# Headless rendering and offline LeRobot for every test process.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

REPO = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    """The project's shared/ folder: beside the checkout (CI's fresh clone) or the workplace's copy."""
    for candidate in (REPO.parent / "shared", Path("/work/shared")):
        if candidate.is_dir():
            return candidate
    return REPO.parent / "shared"
