"""The windowed signals of the online engine, one frame at a time: O(1) per frame and entity, no history kept.

`signals_step` takes one frame's positions (E x A), NaN where masked, and gives that frame's smoothed
positions (the trailing average the features use with `config.online`), bit for bit what
`gfvla_data.features.compute_features` gives for the same frame of the whole recording, and hand-object MI
(H, O), equal to it within rounding (1e-12 nats): the same operations in the same order (a sample leaves the
window before the next one enters, Neumaier sums, the c ln c table) on histograms keyed by symbol instead of
dense ids, except that a frame whose entering symbol pair is the one leaving changes nothing (no update at
all, where the batch kernel adds and takes off the same amount). `tests/engine/test_online.py` compares them
frame by frame.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gfvla_data.config import EngineConfig
from gfvla_data.infotheory import clnc_table, neumaier_add


@njit(cache=True)
def _smooth(raw, ring, state, out, t, n):  # pragma: no cover - compiled
    """Trailing mean of n samples per signal, as `infotheory._mean_rows` computes it causally: raw (S,)
    in, out (S,); ring (n, S); state (S, 3): total, compensation, count."""
    for r in range(raw.shape[0]):
        total, comp, cnt = state[r, 0], state[r, 1], state[r, 2]
        if t >= n:
            v = ring[t % n, r]
            if np.isfinite(v):
                total, comp = neumaier_add(total, comp, -1 * v)
                cnt -= 1
        v = raw[r]
        ring[t % n, r] = v
        if np.isfinite(v):
            total, comp = neumaier_add(total, comp, 1 * v)
            cnt += 1
        if cnt == 0:
            total, comp = 0.0, 0.0
            out[r] = np.nan
        else:
            out[r] = (total + comp) / cnt
        state[r, 0], state[r, 1], state[r, 2] = total, comp, cnt


@njit(cache=True)
def _deadband(x, quantum, margin, have, sym, out):  # pragma: no cover - compiled
    """`denoise._deadband_rows` one sample at a time: x (S,) in, bin centres out; have/sym per signal."""
    for r in range(x.shape[0]):
        v = x[r]
        if not np.isfinite(v):
            out[r] = np.nan
            continue
        c = np.floor(v / quantum)
        if not have[r]:
            sym[r] = c
            have[r] = 1
        elif c > sym[r]:
            if v >= (sym[r] + 1.0) * quantum + margin:
                sym[r] = np.floor((v - margin) / quantum)
        elif c < sym[r]:
            if v < sym[r] * quantum - margin:
                sym[r] = np.floor((v + margin) / quantum)
        out[r] = (sym[r] + 0.5) * quantum


@njit(cache=True, inline="always")
def _tally(keys, keys2, counts, size, r, k1, k2, step, clnc):  # pragma: no cover - compiled
    """Add (+1) or remove (-1) one sample of symbol (k1, k2) in histogram r (slots 0..size[r]); returns the
    change of sum(c ln c) and of the number of occupied bins."""
    i = 0
    while i < size[r] and not (keys[r, i] == k1 and keys2[r, i] == k2):
        i += 1
    if i == size[r]:  # a new symbol (only ever on +1)
        keys[r, i], keys2[r, i], counts[r, i] = k1, k2, 0
        size[r] += 1
    c = counts[r, i]
    counts[r, i] = c + step
    occupied = 0
    if step > 0 and c == 0:
        occupied = 1
    elif step < 0 and c == 1:
        occupied = -1
        last = size[r] - 1  # the bin is empty: the last slot takes its place
        keys[r, i], keys2[r, i], counts[r, i] = keys[r, last], keys2[r, last], counts[r, last]
        size[r] = last
    return clnc[c + step] - clnc[c], occupied


@njit(cache=True)
def _mi(
    xs, ys, t, window, quantum, mm, clnc, ring, tables, counts, size, acc, out
):  # pragma: no cover - compiled
    """Windowed (trailing) MI of each signal pair r: xs, ys (S,) bin-centre values (NaN = masked) in, out (S,).
    ring (window, S, 3): symbols and usability of the window's samples; tables/counts/size: per pair three
    histograms (x, y, joint) at rows 3r, 3r+1, 3r+2; acc (S, 5): total, compensation, n, occ_x + occ_y, occ_j."""
    keys, keys2 = tables[0], tables[1]
    for r in range(xs.shape[0]):
        total, comp, n = acc[r, 0], acc[r, 1], int(acc[r, 2])
        occ_xy, occ_j = int(acc[r, 3]), int(acc[r, 4])
        slot = t % window
        vx, vy = xs[r], ys[r]
        usable = np.isfinite(vx) and np.isfinite(vy)
        ex = np.int64(math.floor(vx / quantum)) if usable else np.int64(0)
        ey = np.int64(math.floor(vy / quantum)) if usable else np.int64(0)
        leaving = t >= window and ring[slot, r, 2] == 1
        if leaving and usable and ring[slot, r, 0] == ex and ring[slot, r, 1] == ey:
            # The same symbol pair leaves and enters (a block at rest, a slow hand): the histograms, and with
            # them the MI, stay as they are; the batch kernel's two updates cancel to within rounding.
            continue
        for phase in range(2):
            if phase == 0:
                if not leaving:
                    continue
                sx, sy, step = ring[slot, r, 0], ring[slot, r, 1], -1
            else:
                if not usable:
                    ring[slot, r, 2] = 0
                    continue
                sx, sy, step = ex, ey, 1
                ring[slot, r, 0], ring[slot, r, 1], ring[slot, r, 2] = sx, sy, 1
            da, oa = _tally(keys, keys2, counts, size, 3 * r, sx, 0, step, clnc)
            db, ob = _tally(keys, keys2, counts, size, 3 * r + 1, sy, 0, step, clnc)
            dc, oc = _tally(keys, keys2, counts, size, 3 * r + 2, sx, sy, step, clnc)
            total, comp = neumaier_add(total, comp, dc - da - db)
            occ_xy += oa + ob
            occ_j += oc
            n += step
        if n == 0:
            out[r] = np.nan
        else:
            v = math.log(n) + (total + comp) / n
            if mm:
                v += (occ_xy - occ_j - 1) / (2.0 * n)
            out[r] = max(v, 0.0)
        acc[r, 0], acc[r, 1], acc[r, 2], acc[r, 3], acc[r, 4] = total, comp, n, occ_xy, occ_j


@njit(cache=True)
def signals_step(
    raw,
    t,
    n_smooth,
    window,
    quantum,
    margin,
    mm,
    xi,
    yi,
    clnc,
    sm_ring,
    sm_state,
    sm_out,
    have,
    sym,
    snapped,
    mi_ring,
    tables,
    counts,
    size,
    acc,
    mi_axes,
    mi_out,
):  # pragma: no cover - compiled
    """One frame: raw (E*A,) positions (NaN = masked) -> smoothed (E*A,) into sm_out and MI summed over the
    A axes per hand-object pair into mi_out (pairs,)."""
    if n_smooth > 1:
        _smooth(raw, sm_ring, sm_state, sm_out, t, n_smooth)
        for r in range(raw.shape[0]):
            if not np.isfinite(raw[r]):
                sm_out[r] = np.nan  # the average bridges nothing
    else:
        sm_out[:] = raw
    if margin > 0:
        _deadband(sm_out, quantum, margin, have, sym, snapped)
    else:
        snapped[:] = sm_out
    xs = np.empty(xi.shape[0])
    ys = np.empty(xi.shape[0])
    for r in range(xi.shape[0]):
        xs[r], ys[r] = snapped[xi[r]], snapped[yi[r]]
    _mi(xs, ys, t, window, quantum, mm, clnc, mi_ring, tables, counts, size, acc, mi_axes)
    a_count = xi.shape[0] // max(mi_out.shape[0], 1) if mi_out.shape[0] else 1
    for p in range(mi_out.shape[0]):
        total = 0.0  # summed in axis order, as the batch features do
        for k in range(a_count):
            total += mi_axes[p * a_count + k]
        mi_out[p] = total


class StreamSignals:
    """The state of the per-frame smoothed positions and hand-object MI of a stream of E entities on A axes."""

    def __init__(self, hands: list[int], objects: list[int], e_count: int, a_count: int, fps: float, config):
        cfg: EngineConfig = config
        self.n_smooth = cfg.smoothing_samples
        self.window = cfg.window_samples(fps)
        self.quantum = cfg.quantum_m
        self.margin = cfg.deadband_m
        self.mm = cfg.estimator == "miller_madow"
        s = e_count * a_count
        ph = np.array([h for h in hands for _ in objects], dtype=np.int64)
        po = np.array([o for _ in hands for o in objects], dtype=np.int64)
        axes = np.arange(a_count)
        self.xi = (ph[:, None] * a_count + axes[None, :]).ravel()  # pair-major, axis-minor
        self.yi = (po[:, None] * a_count + axes[None, :]).ravel()
        pairs = len(self.xi)
        w = self.window
        self.clnc = clnc_table(w)
        self.sm_ring = np.full((max(self.n_smooth, 1), s), np.nan)
        self.sm_state = np.zeros((s, 3))
        self.sm = np.empty(s)
        self.have = np.zeros(s, dtype=np.int64)  # 0/1: kept with the other integers (one buffer)
        self.sym = np.zeros(s)
        self.snapped = np.empty(s)
        self.mi_ring = np.zeros((w, pairs, 3), dtype=np.int64)
        self.tables = np.zeros((2, 3 * pairs, w + 1), dtype=np.int64)
        self.counts = np.zeros((3 * pairs, w + 1), dtype=np.int64)
        self.size = np.zeros(3 * pairs, dtype=np.int64)
        self.acc = np.zeros((pairs, 5))
        self.mi_axes = np.empty(pairs)
        self.mi = np.empty(len(hands) * len(objects))
