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


def one_line_error(kind: type[Exception], call, *needles: str) -> str:
    """`call()` raises `kind` (a GfvlaError) whose message is one line holding every needle; returns the message."""
    import pytest

    from gfvla_data.errors import GfvlaError

    with pytest.raises(kind) as info:
        call()
    msg = str(info.value)
    assert isinstance(info.value, GfvlaError)
    assert "\n" not in msg, msg
    for n in needles:
        assert n in msg, f"{n!r} not in {msg!r}"
    return msg


def pytest_sessionfinish(session):
    """The run's controller (not an xdist worker): a SLURM cluster the tests started is stopped."""
    if not hasattr(session.config, "workerinput"):
        from fixtures.slurm import stop_if_started

        stop_if_started()
