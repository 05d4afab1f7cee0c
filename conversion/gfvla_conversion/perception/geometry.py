"""Rigid-transform helpers shared by the back-ends (4x4 homogeneous matrices, roll/pitch/yaw = scipy 'xyz')."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

EULER = "xyz"  # the convention of gfvla_data.tracks (resample_tracks uses Rotation.from_euler("xyz"))


def transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t).reshape(3)
    return T


def from_rvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """The pose of an OpenCV rotation vector and translation (OpenCV's Rodrigues: one C call, where SciPy's
    `from_rotvec` costs ten times as much per marker; the two agree to 1e-15)."""
    import cv2

    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return transform(R, tvec)


def invert(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    return transform(R.T, -R.T @ t)


def pose6(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,), roll/pitch/yaw (3,)) of a 4x4 pose."""
    return T[:3, 3].copy(), Rotation.from_matrix(T[:3, :3]).as_euler(EULER)


def pose6_many(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`pose6` of poses (N, 4, 4): positions (N, 3) and roll/pitch/yaw (N, 3), in one rotation conversion."""
    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    return T[:, :3, 3].copy(), Rotation.from_matrix(T[:, :3, :3]).as_euler(EULER)


def from_pose6(position: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    return transform(Rotation.from_euler(EULER, rpy).as_matrix(), position)


def angle_between(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Geodesic angle (rad) between two rotation matrices."""
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def fuse_poses(
    poses: list[np.ndarray], weights: list[float], outlier_rad: float = np.deg2rad(45)
) -> np.ndarray:
    """Weighted fusion of pose estimates of one rigid entity (several markers and/or cameras).

    Estimates whose rotation is more than `outlier_rad` from the most confident one are dropped first (a
    flipped small marker must not drag the mean); positions are averaged with the weights, rotations by the
    weighted quaternion mean. One group of `fuse_pose_groups`.
    """
    if not any(np.all(np.isfinite(T)) for T in poses):
        raise ValueError("fuse_poses: no finite pose estimate")
    return fuse_pose_groups(
        np.stack(poses),
        np.asarray(weights, dtype=float),
        np.zeros(len(poses), dtype=np.int64),
        1,
        outlier_rad,
    )[0]


def fuse_pose_groups(
    poses: np.ndarray,
    weights: np.ndarray,
    groups: np.ndarray,
    n_groups: int,
    outlier_rad: float = np.deg2rad(45),
) -> np.ndarray:
    """`fuse_poses` for many entities at once: estimates `poses` (N, 4, 4) with `weights` (N,) belong to group
    `groups[i]` in [0, n_groups); returns one fused pose per group (n_groups, 4, 4), NaN for a group without a
    finite estimate. One rotation conversion and one batch of 4x4 eigen-decompositions for all groups (the
    quaternion mean of SciPy's `Rotation.mean`), instead of a few SciPy calls per entity and frame."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    groups = np.asarray(groups, dtype=np.int64).reshape(-1)
    out = np.full((n_groups, 4, 4), np.nan)
    idx = np.flatnonzero(np.all(np.isfinite(poses), axis=(1, 2)))
    if idx.size == 0:
        return out
    # A weight that is not a finite non-negative number counts as zero (the estimate stays, with the least say).
    w = np.asarray(weights, dtype=float).reshape(-1)
    w = np.where(np.isfinite(w) & (w > 0), w, 0.0)
    # The most confident estimate of each group (the first one on ties), the reference for the outlier test.
    order = idx[np.lexsort((idx, -w[idx], groups[idx]))]
    heads = order[np.r_[True, groups[order][1:] != groups[order][:-1]]]
    best = np.full(n_groups, -1)
    best[groups[heads]] = heads
    R_ref = poses[best[groups[idx]], :3, :3]
    cos = (np.einsum("kij,kij->k", poses[idx, :3, :3], R_ref) - 1.0) / 2.0  # trace(Ra^T Rb) = sum(Ra * Rb)
    keep = idx[np.arccos(np.clip(cos, -1.0, 1.0)) <= outlier_rad]
    g, wk = groups[keep], w[keep] + 1e-9
    t = np.zeros((n_groups, 3))
    np.add.at(t, g, wk[:, None] * poses[keep, :3, 3])
    count = np.bincount(g, minlength=n_groups)
    fused = np.flatnonzero(count > 0)
    t[fused] /= np.bincount(g, wk, n_groups)[fused, None]
    single = keep[count[g] == 1]  # nothing to average (and no eigen-decomposition to go wrong)
    out[groups[single], :3, :3] = poses[single, :3, :3]
    multi = count[g] > 1
    if multi.any():
        q = Rotation.from_matrix(poses[keep[multi], :3, :3]).as_quat()
        K = np.zeros((n_groups, 4, 4))
        np.add.at(K, g[multi], wk[multi, None, None] * q[:, :, None] * q[:, None, :])
        many = np.flatnonzero(count > 1)
        _, v = np.linalg.eigh(K[many])
        out[many, :3, :3] = Rotation.from_quat(v[:, :, -1]).as_matrix()
    out[fused, :3, 3] = t[fused]
    out[fused, 3] = [0.0, 0.0, 0.0, 1.0]
    return out


def median_depth(depth_m: np.ndarray, u: float, v: float, radius: int = 2) -> float:
    """Median of the valid (non-zero) depth values in a (2r+1)^2 window at pixel (u, v); NaN if none."""
    h, w = depth_m.shape
    x, y = int(round(u)), int(round(v))
    if not (0 <= x < w and 0 <= y < h):
        return float("nan")
    win = depth_m[max(0, y - radius) : y + radius + 1, max(0, x - radius) : x + radius + 1]
    good = win[win > 0]
    return float(np.median(good)) if good.size else float("nan")


def undistort_pixel(u: float, v: float, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Normalised ray (x/z, y/z, 1) through pixel (u, v)."""
    import cv2

    p = cv2.undistortPoints(np.array([[[u, v]]], dtype=np.float64), K, dist).reshape(2)
    return np.array([p[0], p[1], 1.0])


def undistort_pixels(uv: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Normalised rays (x/z, y/z, 1) through pixels `uv` (N, 2), in one OpenCV call."""
    import cv2

    p = cv2.undistortPoints(np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2), K, dist).reshape(-1, 2)
    return np.column_stack([p, np.ones(len(p))])
