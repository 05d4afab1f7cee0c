"""Where an entity starts and stops moving: the onset fit of boundary refinement (`gfvla_data.boundaries`
describes the model), compiled with numba.

`motion_onset` takes the raw positions around a detected onset, finds the rest level, the sensor's noise, the
samples to fit (from the rest, after its last settling step, until the block has covered its reach) and the
best onset on a half-frame grid; `motion_stop` is the same run backwards in time. The compiled steps reproduce
numpy's arithmetic (medians, norms, sums in numpy's order), so an onset does not depend on how it was computed.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from gfvla_data.numpy_sum import pairwise_sum

_REACH_FRACTION = 0.5
"""The onset fit uses the samples until the block has covered this fraction of its whole displacement (the
accelerating half of a smooth motion, where the cubic-quartic model holds)..."""
_MIN_REACH = 6.0
"""... and at least this many noise levels (sigma per axis, times sqrt(axes)) and half a quantum: below that
nothing moved that the engine resolves (a block settling a few millimetres as it is let go is no motion), ..."""
_MAX_REACH = 24.0
"""... and at most this many (or two quanta, if more): with precise tracks the fit stays on the first,
accelerating part of the motion (a hand's motion is often a chain of short smooth strokes)."""
_STEP_NOISE = 8.0
"""A one-frame jump of more than this many noise levels near rest is a settling step, not motion noise."""
_QUIET = 3  # samples without such a jump after it that make it a step between two rest levels
_GRID = 0.5  # frames between candidate onsets


def noise_sigma(seg: np.ndarray) -> float:
    """Per-axis sensor noise of a (n, A) stretch of raw positions at rest or moving smoothly: the robust
    spread of second differences (which cancel smooth motion) divided by sqrt(6)."""
    return float(_noise_sigma_rows(seg))


def motion_onset(
    pos: np.ndarray, detected: int, half: int, lo: int = 0, hi: int | None = None, quantum: float = 0.01
) -> float | None:
    """The frame (on a half-frame grid) where the entity whose raw positions are `pos` (T, A; NaN = masked)
    starts moving, searched within `detected` +- `half`; only samples in [lo, hi) are used, and [lo, hi)
    should hold the rest before and the whole motion. None when the data show no onset there."""
    t_count = pos.shape[0]
    hi = t_count if hi is None else hi
    start, end, c0, u = _fit_range(pos, int(detected), int(half), int(lo), int(hi), float(quantum))
    if start < 0:
        return None
    x = (pos[start:end] - c0) @ u  # the displacement along the motion
    onset = _onset_fit(x, start, int(detected), int(half))
    return None if np.isnan(onset) else float(onset)


@njit(cache=True)
def _median_of_sorted(v):  # pragma: no cover - compiled
    """np.median of a sorted, non-empty 1-D array: the middle value, or the mean of the two middle ones."""
    h = len(v) // 2
    if len(v) % 2:
        return v[h]
    return (v[h - 1] + v[h]) / 2.0


@njit(cache=True)
def _finite_rows(seg):  # pragma: no cover - compiled
    """The rows of a (n, A) array whose every value is finite."""
    keep = np.empty(seg.shape[0], dtype=np.bool_)
    for i in range(seg.shape[0]):
        keep[i] = True
        for a in range(seg.shape[1]):
            if not np.isfinite(seg[i, a]):
                keep[i] = False
                break
    return seg[keep]


@njit(cache=True)
def _noise_sigma_rows(seg):  # pragma: no cover - compiled
    """`noise_sigma` (NaN when fewer than five rows are finite)."""
    ok = _finite_rows(seg)
    n, a_count = ok.shape
    if n < 5:
        return np.nan
    d2 = np.empty((n - 2) * a_count)
    for i in range(n - 2):
        for a in range(a_count):  # zero-median for rest and smooth motion
            d2[i * a_count + a] = abs(ok[i + 2, a] - 2.0 * ok[i + 1, a] + ok[i, a])
    d2.sort()
    return 1.4826 * _median_of_sorted(d2) / np.sqrt(6.0)


@njit(cache=True)
def _row_distance(seg, c0):  # pragma: no cover - compiled
    """Euclidean distance of each row of `seg` from `c0` (NaN where a value is masked)."""
    out = np.empty(seg.shape[0])
    for i in range(seg.shape[0]):
        s = 0.0
        for a in range(seg.shape[1]):
            d = seg[i, a] - c0[a]
            s += d * d
        out[i] = np.sqrt(s)
    return out


@njit(cache=True)
def _fit_range(pos, detected, half, lo, hi, quantum):  # pragma: no cover - compiled
    """The samples `motion_onset` fits: (start, end, c0), the rest level c0 (per axis) and the range [start,
    end) from the rest (after its last settling step) until the block has covered its reach; start = -1 when
    the data show no motion to fit there."""
    t_count, a_count = pos.shape
    none = (-1, -1, np.zeros(a_count), np.zeros(a_count))
    # Three windows after the detected onset hold enough of any motion (the fit stops at `_MAX_REACH` anyway).
    hi = min(hi, t_count, detected + 6 * half)
    start = max(lo, detected - 2 * half)
    if hi - start < 8:
        return none
    rest = _finite_rows(pos[start : max(start + 3, detected - half)])
    if rest.shape[0] < 2:
        return none
    c0 = np.empty(a_count)
    for a in range(a_count):
        c0[a] = _median_of_sorted(np.sort(rest[:, a]))
    sigma = _noise_sigma_rows(rest)  # the sensor's noise where the entity rests
    if not np.isfinite(sigma):
        sigma = _noise_sigma_rows(pos[start:hi])
    sigma = max(sigma, 1e-5) if np.isfinite(sigma) else 1e-4
    disp = _row_distance(pos[start:hi], c0)
    for i in range(len(disp)):
        if np.isnan(disp[i]):
            disp[i] = 0.0
    noise = sigma * np.sqrt(a_count)
    floor = max(_MIN_REACH * noise, quantum / 2)
    total = np.max(disp)
    if total <= floor:
        return none  # nothing moved beyond the noise and the engine's resolution
    reach = min(max(_REACH_FRACTION * total, floor), max(_MAX_REACH * noise, 2 * quantum))
    end = -1
    for i in range(len(disp)):
        if disp[i] > reach and i + start > detected - half:
            end = start + i + 1
            break
    if end < 0:
        return none
    # A settling step on the rest side (the block drops a few millimetres as the hand lets go: a jump far
    # above the noise but below the floor) separates two rest levels; the fit starts after the last one: a
    # jump near rest followed by `_QUIET` samples without one (a rest level), not the growing steps of the
    # motion itself.
    n = end - start
    big = np.zeros(n - 1, dtype=np.bool_)
    for i in range(n - 1):
        s = 0.0
        for a in range(a_count):
            d = pos[start + i + 1, a] - pos[start + i, a]
            s += d * d
        big[i] = np.sqrt(s) > _STEP_NOISE * noise  # False where masked
    last_step = -1
    for i in range(n - 1):
        if not big[i] or i + 1 + start >= detected + half or not (disp[i + 1] < floor and disp[i] < floor):
            continue
        if i >= n - 1 - _QUIET:
            continue  # too close to the end to see a quiet stretch after it
        quiet = True
        for j in range(i + 1, i + 1 + _QUIET):
            if big[j]:
                quiet = False
        if quiet:
            last_step = i + 1
    if last_step >= 0:
        start = start + last_step
        c0 = _nan_median_rows(pos[start : min(start + 3, end)])
    u = pos[end - 1] - c0  # the direction of the motion
    norm = 0.0
    for a in range(a_count):
        norm += u[a] * u[a]
    u = u / np.sqrt(norm)
    return start, end, c0, u


@njit(cache=True)
def _onset_fit(x, start, detected, half):  # pragma: no cover - compiled
    """The onset on the half-frame grid within `detected` +- `half` that fits the displacements x (frames
    start, start + 1, ...; NaN = masked) best, or NaN when no fit beats rest alone."""
    keep = np.isfinite(x)
    t = np.arange(start, start + len(x)).astype(np.float64)[keep]
    x = x[keep]
    if len(x) < 6:
        return np.nan
    first = max(float(start), float(detected - half))
    stop = min(float(start + len(keep) - 2), float(detected + half)) + 1e-9
    count = int(np.ceil((stop - first) / _GRID))
    if count <= 0:
        return np.nan
    t0s = first + np.arange(count) * _GRID
    k, rss = _best_onset(t, x, t0s)
    mean = pairwise_sum(x) / len(x)
    sq = np.empty(len(x))
    for i in range(len(x)):
        sq[i] = (x[i] - mean) * (x[i] - mean)
    rest_rss = pairwise_sum(sq)  # the fit of rest alone
    return t0s[k] if k >= 0 and rss < rest_rss else np.nan


@njit(cache=True)
def _nan_median_rows(seg):  # pragma: no cover - compiled
    """np.nanmedian(seg, axis=0): per column, the median of its finite values (NaN when it has none)."""
    out = np.empty(seg.shape[1])
    for a in range(seg.shape[1]):
        col = seg[:, a]
        out[a] = _median_of_sorted(np.sort(col[~np.isnan(col)])) if np.any(~np.isnan(col)) else np.nan
    return out


@njit(cache=True)
def _best_onset(t, x, t0s):  # pragma: no cover - compiled
    """Least squares of x ~ c + a d^3 + b d^4, d = max(t - t0, 0), for each candidate t0 (3x3 normal
    equations, RSS = x.x - coef.(B^T x)); the candidate with the smallest RSS whose cubic term moves away from
    rest, and that RSS (index -1 when none does)."""
    n = len(x)
    xx = 0.0
    sx = 0.0
    for i in range(n):
        xx += x[i] * x[i]
        sx += x[i]
    best_k, best_rss = -1, np.inf
    g = np.empty((3, 3))
    r = np.empty(3)
    for c in range(len(t0s)):
        s3 = s4 = s6 = s7 = s8 = sx3 = sx4 = 0.0
        for i in range(n):
            d = t[i] - t0s[c]
            if d > 0.0:
                d3 = d * d * d
                d4 = d3 * d
                s3 += d3
                s4 += d4
                s6 += d3 * d3
                s7 += d3 * d4
                s8 += d4 * d4
                sx3 += x[i] * d3
                sx4 += x[i] * d4
        ridge = 1e-12 * max(s8, float(n))
        g[0, 0], g[0, 1], g[0, 2] = n + ridge, s3, s4
        g[1, 0], g[1, 1], g[1, 2] = s3, s6 + ridge, s7
        g[2, 0], g[2, 1], g[2, 2] = s4, s7, s8 + ridge
        r[0], r[1], r[2] = sx, sx3, sx4
        coef = np.linalg.solve(g, r)
        if coef[1] <= 0.0:  # the motion must start by moving away from rest
            continue
        rss = xx - (coef[0] * r[0] + coef[1] * r[1] + coef[2] * r[2])
        if rss < best_rss:
            best_k, best_rss = c, rss
    return best_k, best_rss


def motion_stop(
    pos: np.ndarray, detected: int, half: int, lo: int = 0, hi: int | None = None, quantum: float = 0.01
) -> float | None:
    """The frame where the entity comes to rest (the last frame of its motion), near `detected`:
    `motion_onset` run backwards in time."""
    t_count = pos.shape[0]
    hi = t_count if hi is None else min(hi, t_count)
    rev = pos[::-1]
    r = motion_onset(rev, t_count - 1 - detected, half, t_count - hi, t_count - lo, quantum)
    return None if r is None else t_count - 1 - r
