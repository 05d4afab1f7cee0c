"""Rotations and poses. Convention everywhere: roll, pitch, yaw = extrinsic x-y-z Euler angles (ROS RPY),
quaternions in MuJoCo order (w, x, y, z)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def quat_from_rpy(rpy) -> np.ndarray:
    # Closed form of Rz(yaw) Ry(pitch) Rx(roll); scipy's Rotation is ~50x slower per call in the physics loop.
    r, p, y = (0.5 * float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def rpy_from_quat(q) -> np.ndarray:
    w, x, y, z = (float(v) for v in q)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def rot_from_quat(q) -> Rotation:
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w])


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


def quat_mul(a, b) -> np.ndarray:
    """Hamilton product a * b of (w, x, y, z) quaternions."""
    aw, ax, ay, az = (float(v) for v in a)
    bw, bx, by, bz = (float(v) for v in b)
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def rotation_error(q_a, q_b, symmetry: int = 1) -> float:
    """Angle (rad) between two orientations, minimised over the shape's rotations about its own z axis.

    Closed form (the success check calls it 50 times per simulated second per goal block; scipy's Rotation
    costs ~2 ms a call): the angle of conj(q_a) * q_b * q_k is 2 acos |<q_a, q_b * q_k>|, q_k the k-th
    symmetry about z."""
    qa = np.asarray(q_a, dtype=float) / np.linalg.norm(q_a)
    qb = np.asarray(q_b, dtype=float) / np.linalg.norm(q_b)
    best = np.pi
    for k in range(symmetry):
        h = np.pi * k / symmetry
        d = abs(float(np.dot(qa, quat_mul(qb, (np.cos(h), 0.0, 0.0, np.sin(h))))))
        best = min(best, 2.0 * float(np.arccos(min(1.0, d))))
    return best


def min_jerk(s):
    """Minimum-jerk time scaling 10s^3 - 15s^4 + 6s^5 on [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)
