"""Marker poses from a registered depth image, for all markers of a frame at once.

Per marker: points just inside its four corners (edge pixels may see the background), each the median of the
valid depth in a small window, back-projected and aligned to the marker model by least squares (Kabsch). The
window medians, the back-projections and the 3x3 SVDs run as a few array operations over every marker of the
frame instead of one small NumPy call per probe: a frame holds a dozen markers, and the per-call overhead was
most of the perception time. Depth stays in the sensor's integer units until a window is read (`scale` turns
it into metres), so a frame is never converted as a whole.
"""

from __future__ import annotations

import numpy as np

from gfvla_conversion.perception.geometry import undistort_pixels

PROBE_INSET = 0.2  # probes sit this fraction of the way from each corner to the marker centre
FIT_TOLERANCE = (
    0.25  # largest probe residual, as a fraction of the probe square's edge, of a plane seen whole
)


def median_depths(depth: np.ndarray, uv: np.ndarray, radii: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Median of the valid (> 0) depth values times `scale` in the (2r+1)^2 window at each pixel `uv` (N, 2)
    with radius `radii` (N,); NaN where the pixel is off the image or its window holds no valid value.

    Equals `geometry.median_depth(depth * scale, u, v, r)` point by point (windows are cut at the image border)."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    radii = np.broadcast_to(np.asarray(radii, dtype=np.int64), (len(uv),))
    out = np.full(len(uv), np.nan)
    h, w = depth.shape
    x, y = np.rint(uv[:, 0]), np.rint(uv[:, 1])  # round half to even, as Python's round()
    inside = np.isfinite(x) & np.isfinite(y) & (x >= 0) & (x < w) & (y >= 0) & (y < h)
    for r in np.unique(radii[inside]):
        sel = np.flatnonzero(inside & (radii == r))
        offsets = np.arange(-r, r + 1)
        ys = y[sel].astype(np.int64)[:, None] + offsets  # (P, 2r+1)
        xs = x[sel].astype(np.int64)[:, None] + offsets
        on_image = ((ys >= 0) & (ys < h))[:, :, None] & ((xs >= 0) & (xs < w))[:, None, :]
        win = (
            depth[np.clip(ys, 0, h - 1)[:, :, None], np.clip(xs, 0, w - 1)[:, None, :]].astype(np.float64)
            * scale
        )
        good = on_image & (win > 0)
        # Invalid values sort first as -inf; the median of the n valid ones is then at the end of each row.
        vals = np.sort(np.where(good, win, -np.inf).reshape(len(sel), -1), axis=1)
        n = good.reshape(len(sel), -1).sum(axis=1)
        width = vals.shape[1]
        rows = np.arange(len(sel))
        lo = np.clip(width - n + (n - 1) // 2, 0, width - 1)
        hi = np.clip(width - n + n // 2, 0, width - 1)
        med = (vals[rows, lo] + vals[rows, hi]) / 2
        out[sel] = np.where(n > 0, med, np.nan)
    return out


def marker_sides(corners: np.ndarray) -> np.ndarray:
    """Mean edge length (px) of each marker's corner quadrilateral, corners (M, 4, 2) -> (M,)."""
    corners = np.asarray(corners, dtype=np.float64)
    return np.linalg.norm(corners - corners[:, [3, 0, 1, 2]], axis=2).mean(axis=1)


def depth_marker_poses(
    models: np.ndarray,
    corners: np.ndarray,
    ranges: np.ndarray,
    depth: np.ndarray,
    scale: float,
    K: np.ndarray,
    dist: np.ndarray,
    tolerance: float,
) -> list[np.ndarray | None]:
    """Camera-frame poses (4x4) of M markers from depth, or None per marker.

    `models` (M, 4, 3): each marker's corners in its own frame; `corners` (M, 4, 2): their image positions;
    `ranges` (M,): PnP's range of each marker. A marker gets None when a probe has no depth, the mean probe
    depth disagrees with its PnP range by more than `tolerance` (an occluder), or the probes do not lie on the
    marker's square (an occluder or the block's edge under a probe)."""
    models = np.asarray(models, dtype=np.float64).reshape(-1, 4, 3)
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    ranges = np.asarray(ranges, dtype=np.float64).reshape(-1)
    m = len(corners)
    result: list[np.ndarray | None] = [None] * m
    if m == 0:
        return result
    probes = corners + PROBE_INSET * (corners.mean(axis=1, keepdims=True) - corners)
    radii = np.maximum(1, (marker_sides(corners) / 16).astype(np.int64))
    z = median_depths(depth, probes.reshape(-1, 2), np.repeat(radii, 4), scale).reshape(m, 4)
    ok = np.all(np.isfinite(z), axis=1)
    ok[ok] = np.abs(z[ok].mean(axis=1) - ranges[ok]) <= tolerance * ranges[ok]
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return result
    model = models[idx] + PROBE_INSET * (models[idx].mean(axis=1, keepdims=True) - models[idx])
    pts = undistort_pixels(probes[idx].reshape(-1, 2), K, dist).reshape(-1, 4, 3) * z[idx][:, :, None]
    mc, pc = model.mean(axis=1), pts.mean(axis=1)
    H = np.swapaxes(model - mc[:, None], 1, 2) @ (pts - pc[:, None])
    U, _, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, 1, 2), np.swapaxes(U, 1, 2)
    D = np.tile(np.eye(3), (len(idx), 1, 1))
    D[:, 2, 2] = np.sign(np.linalg.det(V @ Ut))
    R = V @ D @ Ut
    residual = np.linalg.norm(np.einsum("kij,kpj->kpi", R, model - mc[:, None]) + pc[:, None] - pts, axis=2)
    edge = np.linalg.norm(model[:, 0] - model[:, 1], axis=1)
    for k, i in enumerate(idx):
        if not residual[k].max() <= FIT_TOLERANCE * edge[k]:  # NaN residuals fail too
            continue
        T = np.eye(4)
        T[:3, :3] = R[k]
        T[:3, 3] = pc[k] - R[k] @ mc[k]
        result[i] = T
    return result
