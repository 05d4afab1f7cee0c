"""Rotations and poses. Convention everywhere: roll, pitch, yaw = extrinsic x-y-z Euler angles (ROS RPY),
quaternions in MuJoCo order (w, x, y, z)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def quat_from_rpy(rpy) -> np.ndarray:
    x, y, z, w = Rotation.from_euler("xyz", rpy).as_quat()
    return np.array([w, x, y, z])


def rpy_from_quat(q) -> np.ndarray:
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w]).as_euler("xyz")


def rot_from_quat(q) -> Rotation:
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w])


def quat_from_rot(r: Rotation) -> np.ndarray:
    x, y, z, w = r.as_quat()
    return np.array([w, x, y, z])


def matrix(pos, quat) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rot_from_quat(quat).as_matrix()
    t[:3, 3] = pos
    return t


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def yaw_error(a: float, b: float, symmetry: int) -> float:
    """Smallest |a - b| for a shape that looks the same every 2*pi/symmetry about z."""
    period = 2 * np.pi / symmetry
    d = (a - b) % period
    return float(min(d, period - d))


def rotation_error(q_a, q_b, symmetry: int = 1) -> float:
    """Angle (rad) between two orientations, minimised over the shape's rotations about its own z axis."""
    ra, rb = rot_from_quat(q_a), rot_from_quat(q_b)
    best = np.pi
    for k in range(symmetry):
        rk = Rotation.from_euler("z", 2 * np.pi * k / symmetry)
        best = min(best, float((ra.inv() * rb * rk).magnitude()))
    return best


def min_jerk(s):
    """Minimum-jerk time scaling 10s^3 - 15s^4 + 6s^5 on [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s * s)
