"""The table plane of one depth camera: RANSAC over back-projected depth points, refined by least squares.

The plane is the one with the most points within `inlier_m` of it; it must hold at least `min_fraction` of the
valid depth points (a table seen by the camera fills much of its view), else there is no table plane and the
caller says so in one line. The normal is turned towards the camera, so heights above the table are positive.
The search is seeded: the same depth image gives the same plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TablePlane:
    normal: np.ndarray  # (3,) unit, camera frame, pointing towards the camera
    offset: float  # height of camera-frame point p above the table: normal @ p + offset
    inlier_fraction: float  # share of the valid depth points on the plane

    def table_frame(self, x_hint: np.ndarray) -> np.ndarray:
        """T_camera_table (4x4): origin on the plane below the camera, z = the normal, x = `x_hint` (a camera-frame
        direction, e.g. the world's x axis) projected onto the plane."""
        z = self.normal
        x = np.asarray(x_hint, dtype=np.float64) - z * float(np.dot(x_hint, z))
        if np.linalg.norm(x) < 1e-6:  # the hint is along the normal: any in-plane direction will do
            x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2] = x, np.cross(z, x), z
        T[:3, 3] = -self.offset * z
        return T


def fit_table_plane(
    points: np.ndarray,
    inlier_m: float = 0.006,
    iterations: int = 200,
    min_fraction: float = 0.3,
    seed: int = 0,
) -> TablePlane | None:
    """The dominant plane of camera-frame `points` (N, 3), or None when no plane holds `min_fraction` of them."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) < 50:
        return None
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(points), size=(iterations, 3))
    a, b, c = points[picks[:, 0]], points[picks[:, 1]], points[picks[:, 2]]
    normals = np.cross(b - a, c - a)
    norm = np.linalg.norm(normals, axis=1)
    good = norm > 1e-9
    if not good.any():
        return None
    normals, a = normals[good] / norm[good, None], a[good]
    offsets = -np.einsum("ij,ij->i", normals, a)
    # All hypotheses scored at once against a subsample; the winner is refined on every point.
    sample = points[rng.integers(0, len(points), size=min(len(points), 4000))]
    counts = (np.abs(sample @ normals.T + offsets) < inlier_m).sum(axis=0)
    best = int(np.argmax(counts))
    n, d = normals[best], offsets[best]
    for _ in range(2):  # least squares on the inliers (SVD of the centred points), twice to settle
        inliers = points[np.abs(points @ n + d) < inlier_m]
        if len(inliers) < 3:
            return None
        centre = inliers.mean(axis=0)
        n = np.linalg.svd(inliers - centre, full_matrices=False)[2][2]
        d = -float(n @ centre)
    if d < 0:  # the camera (origin) must be above the table: height of the origin = d > 0
        n, d = -n, -d
    fraction = float(np.count_nonzero(np.abs(points @ n + d) < inlier_m) / len(points))
    if fraction < min_fraction:
        return None
    return TablePlane(n, float(d), fraction)
