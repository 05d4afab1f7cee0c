"""The arm motion both the scripted expert and the plan skills use: a minimum-jerk Cartesian move, one command
per control step."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from lerobot_env_gfvla.geometry import min_jerk

SPEED = 0.35  # m/s for free-space moves


def cartesian_move(
    cmd: dict[str, np.ndarray],
    arm: str,
    pos,
    yaw: float | None = None,
    grip: float | None = None,
    duration: float | None = None,
    dt: float = 0.2,
    min_s: float = 0.4,
) -> Iterator[None]:
    """Move `cmd[arm]` (x, y, z, roll, pitch, yaw, gripper) to `pos` (and yaw / gripper) along a minimum-jerk
    profile, updating it in place once per control step of `dt` seconds; the gripper reaches its goal on the
    last step."""
    start = cmd[arm].copy()
    goal = start.copy()
    goal[:3] = pos
    if yaw is not None:
        goal[5] = yaw
    if grip is not None:
        goal[6] = grip
    if duration is None:
        duration = max(min_s, float(np.linalg.norm(goal[:3] - start[:3])) / SPEED + 0.2)
    n = max(1, int(np.ceil(duration / dt)))
    for i in range(1, n + 1):
        s = min_jerk(i / n)
        cmd[arm] = start + s * (goal - start)
        cmd[arm][6] = goal[6] if i == n or grip is None else start[6] + s * (goal[6] - start[6])
        yield
