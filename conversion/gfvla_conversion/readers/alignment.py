"""Time alignment of irregular sample streams onto one constant-fps grid (pure numpy, no I/O).

Methods: `nearest` (images: index of the closest sample), `linear` (positions, grippers), `slerp`
(orientations, quaternions x y z w) and `hold` (commanded targets: the last sample at or before the grid time).

Coverage rule, the same for every method: a grid time strictly between two samples is covered when those two
neighbouring samples are at most `max_gap_s` apart; a grid time before the first (after the last) sample is
covered when it is at most `max_gap_s` from that sample, whose value is then held. Uncovered grid times come
back as `ok = False`; the caller decides whether that is an error (state, action, cameras) or a mask (object poses).

`worst_dt_s` is the largest |grid time - time of the nearest sample used| over covered grid times (for `hold`,
the age of the held sample).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_EPS = 1e-9


@dataclass
class Aligned:
    values: np.ndarray  # (G, ...) values on the grid (int64 sample indices for `nearest`)
    ok: np.ndarray  # (G,) bool, grid times covered by the samples
    worst_dt_s: float


def frame_grid(duration_s: float, fps: float) -> np.ndarray:
    """Grid times frame_index / fps (s from the episode start) of every frame that fits in `duration_s`."""
    n = int(np.floor(duration_s * fps + 1e-6)) + 1
    return np.arange(max(n, 0), dtype=np.float64) / fps


def _bracket(ts: np.ndarray, grid: np.ndarray, max_gap_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per grid time: index of the sample at or before it (lo), at or after it (hi), and coverage."""
    if len(ts) == 0:
        z = np.zeros(len(grid), dtype=np.int64)
        return z, z, np.zeros(len(grid), dtype=bool)
    hi = np.searchsorted(ts, grid, side="left")  # first sample >= t
    exact = (hi < len(ts)) & (ts[np.minimum(hi, len(ts) - 1)] == grid)
    lo = np.where(exact, hi, hi - 1)
    before, after = lo < 0, hi >= len(ts)
    lo_c, hi_c = np.clip(lo, 0, len(ts) - 1), np.clip(hi, 0, len(ts) - 1)
    span = ts[hi_c] - ts[lo_c]
    ok = span <= max_gap_s + _EPS
    ok[before] = (ts[0] - grid[before]) <= max_gap_s + _EPS
    ok[after] = (grid[after] - ts[-1]) <= max_gap_s + _EPS
    return lo_c, hi_c, ok


def _as_rows(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    return values[:, None] if values.ndim == 1 else values


def _worst(dt: np.ndarray, ok: np.ndarray) -> float:
    return float(np.max(np.abs(dt[ok]))) if ok.any() else float("inf")


def nearest(ts: np.ndarray, grid: np.ndarray, max_gap_s: float) -> Aligned:
    lo, hi, ok = _bracket(ts, grid, max_gap_s)
    if len(ts) == 0:
        return Aligned(lo, ok, float("inf"))
    pick_hi = np.abs(ts[hi] - grid) < np.abs(grid - ts[lo])
    idx = np.where(pick_hi, hi, lo).astype(np.int64)
    return Aligned(idx, ok, _worst(ts[idx] - grid, ok))


def linear(ts: np.ndarray, values: np.ndarray, grid: np.ndarray, max_gap_s: float) -> Aligned:
    """Linear interpolation of (N, D) values; held at the edges."""
    values = _as_rows(values)
    lo, hi, ok = _bracket(ts, grid, max_gap_s)
    out = np.full((len(grid), values.shape[1]), np.nan)
    if len(ts) == 0:
        return Aligned(out, ok, float("inf"))
    tg = np.clip(grid, ts[0], ts[-1])
    for k in range(values.shape[1]):
        out[:, k] = np.interp(tg, ts, values[:, k])
    return Aligned(out, ok, _worst(np.minimum(np.abs(ts[lo] - grid), np.abs(ts[hi] - grid)), ok))


def slerp(ts: np.ndarray, quat_xyzw: np.ndarray, grid: np.ndarray, max_gap_s: float) -> Aligned:
    """Spherical interpolation of (N, 4) quaternions; returns (G, 4) unit quaternions x y z w, held at the edges."""
    from scipy.spatial.transform import Rotation, Slerp

    lo, hi, ok = _bracket(ts, grid, max_gap_s)
    out = np.full((len(grid), 4), np.nan)
    if len(ts) == 0:
        return Aligned(out, ok, float("inf"))
    rot = Rotation.from_quat(quat_xyzw)
    tg = np.clip(grid, ts[0], ts[-1])
    out[:] = rot[0].as_quat() if len(ts) == 1 else Slerp(ts, rot)(tg).as_quat()
    return Aligned(out, ok, _worst(np.minimum(np.abs(ts[lo] - grid), np.abs(ts[hi] - grid)), ok))


def hold(
    ts: np.ndarray, values: np.ndarray, grid: np.ndarray, max_gap_s: float, lead_s: float = 0.0
) -> Aligned:
    """The last sample at or before each grid time (the first sample before the stream starts).

    `lead_s` > 0 counts a sample stamped up to `lead_s` after a grid time as issued at it: at the control
    rate, frame k is the command instant k, and streams whose clocks run a few ms behind must still give command k."""
    values = _as_rows(values)
    lo, _, ok = _bracket(ts - lead_s, grid, max_gap_s)
    if len(ts) == 0:
        return Aligned(np.full((len(grid), values.shape[1]), np.nan), ok, float("inf"))
    return Aligned(values[lo], ok, _worst(grid - ts[lo], ok))


def quat_to_rpy(quat_xyzw: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions to (N, 3) roll pitch yaw, extrinsic 'xyz' (the tracks convention), radians."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(quat_xyzw).as_euler("xyz")
