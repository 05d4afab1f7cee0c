"""Offline boundary refinement: put each relation change found by the windowed measures at the frame where it
happens.

The windowed information measures detect *that* a relation starts or ends, but a centred 1 s window places the
change anywhere within half a window of the true frame (MI rises as soon as the window's leading edge meets
the motion; the window-mean distance leads the instantaneous one). Given the detected labels, each boundary is
moved, searching only within half a window of where it was detected, to the frame where the underlying signal changes:

* **Motion onsets and stops** (the start and end of Coupled-Motion): a smooth motion from rest has zero velocity
  and zero acceleration at its start, so the displacement grows with the cube of time. Along the direction of the
  motion, the block's positions around the detected onset are fitted by least squares as
  ``c + a (t - t0)^3 + b (t - t0)^4`` for t > t0 and ``c`` before (the quartic term absorbs the motion's own
  slowing of the growth); t0, searched on a grid of half frames, is the onset. The fit uses the samples from half a
  window before the detected onset until the block has covered half of its displacement, clipped to between
  `_MIN_REACH` noise levels (and half a quantum) and `_MAX_REACH` noise levels (or two quanta); the noise level is
  estimated from the resting samples, so the fit adapts to the sensor and to the speed. A settling step on the
  rest side (the block dropping a few millimetres as the hand lets go) starts the fit after it. A stop is the same
  fit run backwards in time. Coupled-Motion holds from the onset frame through the stop frame.
* **Rests inside a motion** (a put-down and regrasp shorter than the window, which the windowed MI merges into one
  Coupled-Motion run): where the object stays within `_rest_threshold` of its mean for a third of a window, inside
  the run, that stretch becomes Docked (its ends then refined as stops and onsets); a rest that the fits shrink
  below a third of a window was a slow stretch of the motion and is given back to it.
* **The end of a hand-object relation** (the hand leaves): the first frame where the instantaneous hand-object
  distance (smoothed as the features are, `config.smoothing_samples`) exceeds `config.ho_distance_m`.
* **Object-object relations**: each E-OO / T-OO run that starts or ends by distance moves to the frame where the
  instantaneous object-object distance crosses `config.oo_distance_m`; a run that starts or ends with its hand's
  hand-object relation follows that relation's refined boundary. Frames inside a run where the instantaneous
  distance is beyond `oo_distance_m` (a carried block that skirts the edge of the range, which the window-mean
  distance bridges) lose the relation, and an E-OO run with such a gap starts at the last entry into range: what
  came before was a pass-by (T-OO), the approach that ends in the placement is the last one. An E-OO run that
  follows a T-OO run with another block without a break (the block started near that one and was placed next to
  this one) starts where this block comes within `oo_distance_m`, taking those frames from the T-OO; where it was
  within range all along that T-OO run (a crowded table), the whole run is its approach.

A boundary without a clear signal in its search range (no fit better than rest alone, no crossing) stays where
it was detected. Apart from the rests inside a motion, refinement never adds or removes a relation, and it
never moves a boundary past a neighbouring one. After the hand-object relations, a hand's Docked is cut again
where the other hand's refined Coupled-Motion with the object begins (a handover). Causal (online) labelling
cannot look ahead and is never refined.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from gfvla_data.config import EngineConfig
from gfvla_data.features import InfoFeatures, smoothed_positions
from gfvla_data.interactions import (
    COUPLED_MOTION,
    DOCKED,
    E_OO,
    NONE,
    T_OO,
    FrameLabels,
    end_docked_at_handover,
    runs_of,
)
from gfvla_data.motion_fit import motion_onset, motion_stop, noise_sigma
from gfvla_data.tracks import Tracks


@njit(cache=True)
def _distances(p, q):  # pragma: no cover - compiled
    """Euclidean distance between the rows of two (n, A) position arrays (NaN where either is masked)."""
    out = np.empty(p.shape[0])
    for i in range(p.shape[0]):
        s = 0.0
        for a in range(p.shape[1]):
            d = p[i, a] - q[i, a]
            s += d * d
        out[i] = np.sqrt(s)
    return out


def _crossing(
    dist: np.ndarray, threshold: float, detected: int, half: int, lo: int, hi: int, rising: bool
) -> int | None:
    """The frame nearest `detected` (within +-half, inside [lo, hi]) where `dist` goes above `threshold`
    (rising; the first frame above) or comes within it (falling; the first frame within)."""
    f0, f1 = max(lo, detected - half, 1), min(hi, detected + half, len(dist) - 1)
    if f1 < f0:
        return None
    a, b = dist[f0 - 1 : f1], dist[f0 : f1 + 1]
    with np.errstate(invalid="ignore"):
        hit = (a <= threshold) & (b > threshold) if rising else (a > threshold) & (b <= threshold)
    frames = np.flatnonzero(hit) + f0
    if len(frames) == 0:
        return None
    return int(frames[np.argmin(np.abs(frames - detected))])  # nearest; the earlier one on ties


def refine_boundaries(
    labels: FrameLabels, tracks: Tracks, features: InfoFeatures, config: EngineConfig
) -> None:
    """Move the detected relation boundaries of `labels` (in place) to the frames where the signals change
    (see the module docstring)."""
    half = features.window // 2
    raw = np.array(tracks.position[:, :, : len(features.axes)], dtype=np.float64)
    raw[~tracks.valid] = np.nan
    smooth = smoothed_positions(tracks, config)
    moving: list[list[tuple[int, int]]] = [[] for _ in labels.objects]
    for k in range(len(labels.hands)):
        key = np.where(
            labels.ho_relation[:, k] == COUPLED_MOTION, labels.ho_object[:, k].astype(np.int64), -1
        )
        for s, e, m in runs_of(key):
            if m >= 0:
                moving[m].append((s, e))
    old_ho_obj = labels.ho_object.copy()
    for k, h in enumerate(labels.hands):
        _refine_ho(labels, k, h, raw, smooth, half, config, moving)
    end_docked_at_handover(labels)
    for k in range(len(labels.hands)):
        _refine_oo(labels, k, old_ho_obj[:, k], smooth, half, config)


def _split_at_rests(
    pieces: list[list[int]], smooth: np.ndarray, raw: np.ndarray, half: int, config: EngineConfig
) -> list[list[int]]:
    """Split each Coupled-Motion piece where the object rests inside it for at least a third of a window (a
    put-down and regrasp shorter than the window, which the windowed MI cannot resolve): the rest becomes
    Docked. At rest means staying within `_rest_threshold` of the mean position over a third of a window."""
    span = max(2, (2 * half) // 3)
    out: list[list[int]] = []
    for a, b, r in pieces:
        if r != COUPLED_MOTION or b - a < 3 * span:
            out.append([a, b, r])
            continue
        rests = _rests_inside(smooth[a:b], span // 2, _rest_threshold(raw[a:b], config)) + a
        cur = a
        for r0, r1 in rests.tolist():
            if r1 - r0 >= span and r0 > cur:
                out.append([cur, r0, COUPLED_MOTION])
                out.append([r0, r1, DOCKED])
                cur = r1
        out.append([cur, b, COUPLED_MOTION])
    return [p for p in out if p[1] > p[0]]


@njit(cache=True)
def _rests_inside(seg, h2, thr):  # pragma: no cover - compiled
    """The rests inside a motion whose smoothed positions are `seg` (n, A), as [start, end) rows: where the
    spread of the positions around their mean over 2 h2 + 1 samples centred on a frame (a turnaround moves
    little end to end but spreads widely) stays below `thr`. A quiet centre frame stands for a rest over its
    whole span; overlapping spans are one rest; a rest must lie inside the motion, with motion on both sides."""
    n = seg.shape[0]
    spread = _window_spread(seg, h2)  # centres h2 .. n - h2 - 1; the frames nearer the ends count as moving
    out = np.empty((n, 2), dtype=np.int64)
    k = 0
    i = h2
    while i < n - h2:
        if not spread[i - h2] < thr:  # NaN (masked) counts as moving
            i += 1
            continue
        x = i
        while i < n - h2 and spread[i - h2] < thr:
            i += 1
        if x <= h2 or i >= n - h2:
            continue
        r0, r1 = x - h2 + 1, i + h2 - 1
        if k > 0 and r0 <= out[k - 1, 1]:
            out[k - 1, 1] = max(out[k - 1, 1], r1)
        else:
            out[k, 0], out[k, 1] = r0, r1
            k += 1
    return out[:k]


@njit(cache=True)
def _window_spread(seg, h2):  # pragma: no cover - compiled
    """For each centre c of the (n, A) positions `seg` with h2 samples on either side, the largest distance of
    a sample of seg[c - h2 : c + h2 + 1] from their mean (NaN if any is masked); n - 2 h2 values."""
    n, a_count = seg.shape
    w = 2 * h2 + 1
    out = np.empty(max(n - 2 * h2, 0))
    mean = np.empty(a_count)
    for c in range(len(out)):
        for a in range(a_count):
            s = 0.0
            for j in range(w):
                s += seg[c + j, a]
            mean[a] = s / w
        best = -np.inf
        for j in range(w):
            q = 0.0
            for a in range(a_count):
                d = seg[c + j, a] - mean[a]
                q += d * d
            v = np.sqrt(q)
            if np.isnan(v):
                best = np.nan
                break
            if v > best:
                best = v
        out[c] = best
    return out


def _rest_threshold(raw: np.ndarray, config: EngineConfig) -> float:
    """How far a resting object's smoothed position may seem to stray from its mean: half a quantum, or four
    times the noise of a smoothed sample if the sensor is noisier."""
    sigma = noise_sigma(raw)
    if not np.isfinite(sigma):
        sigma = 0.0
    return max(config.quantum_m / 2, 4 * sigma * np.sqrt(raw.shape[1] / config.smoothing_samples))


def _refine_ho(
    labels: FrameLabels,
    k: int,
    h: int,
    raw: np.ndarray,
    smooth: np.ndarray,
    half: int,
    config: EngineConfig,
    moving: list[list[tuple[int, int]]],
) -> None:
    """Refine hand k's hand-object spans; `moving[m]` lists the detected Coupled-Motion runs of object slot m
    by any hand (a motion's samples end where the object's next motion begins)."""
    rel, obj = labels.ho_relation[:, k], labels.ho_object[:, k]
    t_count = len(rel)
    span_key = np.where(rel != NONE, obj.astype(np.int64), -1)
    spans = [(s, e, m) for s, e, m in runs_of(span_key) if m >= 0]
    new_rel, new_obj = rel.copy(), obj.copy()
    for i, (s, e, m) in enumerate(spans):
        prev_end = spans[i - 1][1] if i > 0 else 0
        next_start = spans[i + 1][0] if i + 1 < len(spans) else t_count
        o = labels.objects[m]
        pos = raw[:, o]
        pieces: list[list[int]] = [[s + a, s + b, r] for a, b, r in runs_of(rel[s:e])]
        pieces = _split_at_rests(pieces, smooth[:, o], raw[:, o], half, config)
        for j, piece in enumerate(pieces):
            a, b, r = piece
            if r != COUPLED_MOTION:
                continue
            # The samples of this motion: from the end of the object's previous motion to its next one.
            pe = max([ee for ss, ee in moving[m] if ee <= a] or [0])
            ns = min([ss for ss, ee in moving[m] if ss >= b] or [t_count])
            lo = pieces[j - 1][0] + 1 if j > 0 else prev_end
            hi = pieces[j + 1][1] - 1 if j + 1 < len(pieces) else next_start
            onset = motion_onset(pos, a, half, pe, ns, config.quantum_m)
            if onset is not None:
                piece[0] = int(np.clip(np.floor(onset + 0.5), lo, b - 1))
                if j > 0:
                    pieces[j - 1][1] = piece[0]
            stop = motion_stop(pos, b - 1, half, max(pe, piece[0] - 2 * half), ns, config.quantum_m)
            if stop is not None:
                piece[1] = int(np.clip(np.floor(stop + 0.5) + 1, piece[0] + 1, hi))
                if j + 1 < len(pieces):
                    pieces[j + 1][0] = piece[1]
        # A rest found inside a motion that the fits shrink below a third of a window was a slow stretch of it.
        span = max(2, (2 * half) // 3)
        for j in range(1, len(pieces) - 1):
            if (
                pieces[j][2] == DOCKED
                and pieces[j][1] - pieces[j][0] < span
                and pieces[j - 1][2] == COUPLED_MOTION
                and pieces[j + 1][2] == COUPLED_MOTION
            ):
                pieces[j][2] = COUPLED_MOTION
        # The hand leaves: instantaneous distance beyond d_th.
        last = pieces[-1]
        if last[2] == DOCKED:
            lo, hi = max(0, last[1] - half - 1), min(t_count, last[1] + half + 1)
            d = _distances(smooth[lo:hi, h], smooth[lo:hi, o])
            f = _crossing(
                d, config.ho_distance_m, last[1] - lo, half, last[0] + 1 - lo, next_start - lo, rising=True
            )
            if f is not None:
                last[1] = f + lo
        new_rel[s:e], new_obj[s:e] = NONE, -1
        for a, b, r in pieces:
            if b > a:
                new_rel[a:b], new_obj[a:b] = r, m
    labels.ho_relation[:, k], labels.ho_object[:, k] = new_rel, new_obj


def _refine_oo(
    labels: FrameLabels, k: int, old_ho_obj: np.ndarray, smooth: np.ndarray, half: int, config: EngineConfig
) -> None:
    """Refine hand k's OO runs (see the module docstring); `old_ho_obj` is its HO object column before HO
    refinement (a run that began or ended with the old hold follows the new one)."""
    ho_obj = labels.ho_object[:, k]
    rel, obj = labels.oo_relation[:, k], labels.oo_object[:, k]
    t_count = len(rel)
    key = np.where(rel != NONE, (rel.astype(np.int64) * 65536 + old_ho_obj) * 65536 + obj, -1)
    runs = [(s, e, kk) for s, e, kk in runs_of(key) if kk >= 0]
    new_rel = np.zeros_like(rel)
    new_obj = np.full_like(obj, -1)
    thr = config.oo_distance_m
    for i, (s, e, kk) in enumerate(runs):
        r, m, b = kk // 65536**2, (kk // 65536) % 65536, kk % 65536
        lo, hi = max(0, s - 2 * half), min(t_count, e + 2 * half)  # everything below happens in [lo, hi)
        pk = runs[i - 1][2] if i > 0 and runs[i - 1][1] == s else -1
        follows_pass = r == E_OO and pk // 65536**2 == T_OO and (pk // 65536) % 65536 == m and pk % 65536 != b
        if follows_pass:
            lo = min(lo, runs[i - 1][0])  # that T-OO run may turn out to be this placement's approach
        d = _distances(smooth[lo:hi, labels.objects[m]], smooth[lo:hi, labels.objects[b]])
        holds = ho_obj[lo:hi] == m
        after_prev = (
            i > 0 and runs[i - 1][1] == s
        )  # a relation change of the same hand, not a distance change
        before_next = i + 1 < len(runs) and runs[i + 1][0] == e
        a2, b2 = s, e
        takes_over = False  # a placement whose approach the windows left to a T-OO with another block
        if follows_pass:
            f = _crossing(d, thr, s - lo, half, 1, e - 1 - lo, rising=False)
            if f is not None and f + lo < s:
                a2, takes_over = f + lo, True
            elif f is None:
                # No entry near the detected start: on a crowded table the block may have been within range
                # of this one all along the T-OO run (a row 6 cm apart), which is then the approach.
                ps = runs[i - 1][0]
                with np.errstate(invalid="ignore"):
                    if s > ps and not np.any(d[ps - lo : s - lo] > thr):
                        a2, takes_over = ps, True
        if not after_prev:
            if (
                s == 0 or old_ho_obj[s - 1] != m
            ):  # the run began with the hand's hold on m: follow its new start
                before = np.concatenate((np.array([lo > 0 and ho_obj[lo - 1] == m]), holds[:-1]))
                starts = np.flatnonzero(holds & ~before) + lo
                starts = starts[np.abs(starts - s) <= half]
                if len(starts):
                    a2 = int(starts[np.argmin(np.abs(starts - s))])
            else:
                f = _crossing(d, thr, s - lo, half, 1, e - 1 - lo, rising=False)
                a2 = f + lo if f is not None else s
        if not before_next:
            if (
                e == t_count or old_ho_obj[e] != m
            ):  # the run ended with the hand's hold on m: follow its new end
                after = np.concatenate((holds[1:], np.array([hi < t_count and ho_obj[hi] == m])))
                ends = np.flatnonzero(holds & ~after) + lo + 1
                ends = ends[np.abs(ends - e) <= half]
                if len(ends):
                    b2 = int(ends[np.argmin(np.abs(ends - e))])
            else:
                f = _crossing(d, thr, e - lo, half, a2 + 1 - lo, hi - 1 - lo, rising=True)
                b2 = f + lo if f is not None else e
        a2, b2 = max(a2, lo), min(b2, hi)
        run_rel = np.full(b2 - a2, r, dtype=new_rel.dtype)
        with np.errstate(invalid="ignore"):
            beyond = d[a2 - lo : b2 - lo] > thr
        if beyond.any():  # the windowed distance bridged frames where the blocks were farther apart than d_oo
            run_rel[beyond] = NONE
            if r == E_OO:  # the placement's approach is the last entry into range; what came before passed by
                last_out = int(np.flatnonzero(beyond)[-1])
                run_rel[:last_out][~beyond[:last_out]] = T_OO
        free = (new_rel[a2:b2] == NONE) | ((new_rel[a2:b2] == T_OO) if takes_over else False)
        mine = holds[a2 - lo : b2 - lo] & free & (run_rel != NONE)
        new_rel[a2:b2][mine], new_obj[a2:b2][mine] = run_rel[mine], b
    labels.oo_relation[:, k], labels.oo_object[:, k] = new_rel, new_obj
