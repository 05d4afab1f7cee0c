"""Sliding-window information measures over quantized signals: entropy, mutual information, means, trends.

Every windowed function takes a 1-D signal (T,) or a stack of S signals (T, S) and returns one value per
sample (same leading shape). All columns go through one compiled kernel call.

Conventions (shared by every function here):

* Quantization: a sample x becomes the integer symbol ``floor(x / quantum)`` (float64 division, world-frame
  origin). Non-finite samples, and samples where the optional ``valid`` mask is False, are *masked*: they are left
  out of the window's histogram (and out of its mean); `quantize` marks them with `MASKED`.
* Windows: for sample t of a signal of length T,
  ``"centered"``: indices ``max(0, t - window//2)`` to ``min(T, t - window//2 + window)`` (end exclusive),
  i.e. truncated at both ends; ``"causal"``: ``max(0, t - window + 1)`` to ``t + 1`` (trailing, for online use).
* Entropy is Shannon's, natural log (nats), of the window's symbol counts; the plug-in value equals
  ``scipy.stats.entropy(counts)``. Mutual information is ``H(X) + H(Y) - H(X, Y)`` over the window's pairs whose
  two samples are both unmasked; the plug-in value equals ``sklearn.metrics.mutual_info_score``.
  ``estimator="miller_madow"`` adds ``(K - 1) / (2 N)`` to each entropy (K occupied bins, N samples) and clips
  MI at 0. A window holding no unmasked sample gives NaN.

Cost: O(T) per signal, independent of the window length (the "slope" trend rule: O(T * samples), see
`is_decreasing`): histograms are updated incrementally (one sample enters,
one leaves), ``sum c ln c`` is kept with a lookup table of ``c ln c`` and compensated (Neumaier) summation so
that rounding error does not grow with T. Symbols are mapped to dense ids per signal first, so histograms are
small arrays. The kernels are numba ``@njit(cache=True)``: the first use in a fresh checkout compiles them
(all five public functions: about 4 s on an idle 2-core machine, 10 s under load); later processes load the
machine code from ``gfvla_data/__pycache__`` in well under a second (the editable install keeps the sources,
and so the cache, in the working tree; ``NUMBA_CACHE_DIR`` moves it).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numba import njit

from gfvla_data.errors import GfvlaError

WindowMode = Literal["centered", "causal"]
Estimator = Literal["plugin", "miller_madow"]
TrendRule = Literal["majority", "slope"]

MASKED = np.iinfo(np.int64).min
"""Symbol `quantize` gives to a non-finite (masked) sample; the windowed functions leave it out."""

# |x / quantum| beyond this leaves no int64 room for the span (max - min + 1) of a signal's symbols.
_MAX_SYMBOL = 2.0**61


# ------------------------------------------------------------------------------------------------------------
# Input checks and shaping (the public boundary).


def _window_offset(window: int, mode: str) -> int:
    """How many samples before t the window starts (before truncation)."""
    if mode == "centered":
        return window // 2
    if mode == "causal":
        return window - 1
    raise GfvlaError(f"window mode {mode!r} is not one of ['centered', 'causal']; pick one")


def _check_window(window: int) -> int:
    if isinstance(window, (bool, np.bool_)) or not isinstance(window, (int, np.integer)) or window < 1:
        raise GfvlaError(f"window={window!r} must be a whole number of samples >= 1")
    return int(window)


def _check_quantum(quantum: float) -> float:
    if not (
        isinstance(quantum, (int, float, np.floating, np.integer)) and np.isfinite(quantum) and quantum > 0
    ):
        raise GfvlaError(f"quantum={quantum!r} must be a positive finite number (metres per symbol)")
    return float(quantum)


def _check_estimator(estimator: str) -> bool:
    if estimator not in ("plugin", "miller_madow"):
        raise GfvlaError(f"estimator {estimator!r} is not one of ['plugin', 'miller_madow']; pick one")
    return estimator == "miller_madow"


def _rows(x: np.ndarray, name: str) -> tuple[np.ndarray, bool]:
    """(T,) or (T, S) float input -> (S, T) C-contiguous float64 rows, and whether the input was 1-D."""
    arr = np.asarray(x)
    if arr.ndim not in (1, 2):
        raise GfvlaError(
            f"{name}: expected a (T,) signal or a (T, S) stack of signals, got shape {arr.shape}"
        )
    if not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer) or arr.dtype == np.bool_
    ):
        raise GfvlaError(f"{name}: expected numbers, got dtype {arr.dtype}")
    one_d = arr.ndim == 1
    arr2 = arr[:, None] if one_d else arr
    return np.ascontiguousarray(arr2.T, dtype=np.float64), one_d


def _valid_rows(valid: np.ndarray | None, shape_ts: tuple[int, int], name: str) -> np.ndarray:
    """Optional mask, (T,) for all columns or (T, S) per column -> (S, T) bool rows (True = use the sample)."""
    t, s = shape_ts
    if valid is None:
        return np.ones((s, t), dtype=np.bool_)
    v = np.asarray(valid)
    if v.dtype != np.bool_:
        raise GfvlaError(f"{name}: valid must be a boolean mask, got dtype {v.dtype}")
    if v.shape == (t,):
        return np.ascontiguousarray(np.broadcast_to(v[None, :], (s, t)))
    if v.shape == (t, s):
        return np.ascontiguousarray(v.T)
    raise GfvlaError(f"{name}: valid has shape {v.shape}; expected ({t},) or ({t}, {s}) to match the signal")


def _raise_on_overflow(bad_row: int, name: str, one_d: bool) -> None:
    if bad_row >= 0:
        where = "" if one_d else f" (column {bad_row})"
        raise GfvlaError(
            f"{name}: |x / quantum| reaches 2**61{where}, beyond int64 symbols; "
            "use a larger quantum or rescale the signal"
        )


def _shape_out(out_rows: np.ndarray, one_d: bool) -> np.ndarray:
    return out_rows[0].copy() if one_d else np.ascontiguousarray(out_rows.T)


def quantize(x: np.ndarray, quantum: float) -> np.ndarray:
    """Integer symbols ``floor(x / quantum)`` (int64, same shape as x); non-finite samples become `MASKED`."""
    quantum = _check_quantum(quantum)
    arr = np.asarray(x, dtype=np.float64)
    finite = np.isfinite(arr)
    scaled = np.where(finite, arr, 0.0) / quantum
    if np.any(np.abs(scaled) >= _MAX_SYMBOL):
        raise GfvlaError(
            f"quantize: |x / quantum| reaches {np.abs(scaled).max():.3g}, beyond int64 symbols; "
            "use a larger quantum or rescale the signal"
        )
    out = np.floor(scaled).astype(np.int64)
    out[~finite] = MASKED
    return out


# ------------------------------------------------------------------------------------------------------------
# Kernels.


@njit(cache=True)
def _symbols(x, ok, quantum, sym, use):
    """sym = floor(x / quantum) and use = True where ok and x is finite; False if a symbol leaves int64 range."""
    for t in range(x.shape[0]):
        v = x[t]
        if ok[t] and math.isfinite(v):
            scaled = v / quantum
            if abs(scaled) >= _MAX_SYMBOL:
                return False
            sym[t] = math.floor(scaled)
            use[t] = True
        else:
            sym[t] = 0
            use[t] = False
    return True


@njit(cache=True)
def _dense_ids(sym, ok):
    """Map the unmasked symbols of one signal to ids 0..K-1 (in value order); masked samples get -1."""
    t_count = sym.shape[0]
    ids = np.full(t_count, -1, dtype=np.int64)
    n = 0
    lo = np.int64(0)
    hi = np.int64(0)
    for t in range(t_count):
        if ok[t]:
            v = sym[t]
            if n == 0 or v < lo:
                lo = v
            if n == 0 or v > hi:
                hi = v
            n += 1
    if n == 0:
        return ids, 0
    span = hi - lo + 1
    if span <= max(4 * n, 4096):
        # Bounded range (the usual case: positions in a room at 1 cm): a direct table, O(T + span).
        table = np.full(span, -1, dtype=np.int64)
        for t in range(t_count):
            if ok[t]:
                table[sym[t] - lo] = 0
        k = 0
        for j in range(span):
            if table[j] == 0:
                table[j] = k
                k += 1
        for t in range(t_count):
            if ok[t]:
                ids[t] = table[sym[t] - lo]
        return ids, k
    # Sparse range: factorize by sorting, O(T log T).
    where = np.empty(n, dtype=np.int64)
    m = 0
    for t in range(t_count):
        if ok[t]:
            where[m] = t
            m += 1
    vals = np.empty(n, dtype=np.int64)
    for i in range(n):
        vals[i] = sym[where[i]]
    order = np.argsort(vals, kind="mergesort")
    k = -1
    prev = np.int64(0)
    for i in range(n):
        v = vals[order[i]]
        if i == 0 or v != prev:
            k += 1
            prev = v
        ids[where[order[i]]] = k
    return ids, k + 1


@njit(cache=True, inline="always")
def _neumaier(total, comp, x):
    s = total + x
    if abs(total) >= abs(x):
        comp += (total - s) + x
    else:
        comp += (x - s) + total
    return s, comp


@njit(cache=True)
def _clnc_table(window):
    table = np.zeros(window + 2, dtype=np.float64)
    for c in range(2, window + 2):
        table[c] = c * math.log(c)
    return table


@njit(cache=True, inline="always")
def _window_bounds(t, t_count, offset, window):
    """[lo, hi) of the window of sample t (see "Windows" above)."""
    return max(0, t - offset), min(t_count, t - offset + window)


@njit(cache=True, inline="always")
def _next_sample(lo, hi, new_lo, new_hi):
    """The next sample to move while the window slides to [new_lo, new_hi): leaving samples first, so counts
    never exceed the window. Returns (index, +1 entering | -1 leaving, lo, hi)."""
    if lo < new_lo:
        return lo, -1, lo + 1, hi
    return hi, 1, lo, hi + 1


@njit(cache=True, inline="always")
def _tally(counts, i, step, clnc):
    """Add (step +1) or remove (step -1) one sample of symbol i; returns the change of sum(c ln c) and of the
    number of occupied bins."""
    c = counts[i]
    counts[i] = c + step
    occupied = 0
    if step > 0 and c == 0:
        occupied = 1
    elif step < 0 and c == 1:
        occupied = -1
    return clnc[c + step] - clnc[c], occupied


@njit(cache=True)
def _entropy_rows(x, ok, quantum, window, offset, miller_madow, out):
    """Windowed entropy of each row of `x` (S, T) into `out` (S, T); returns the first row whose symbols
    overflow, or -1."""
    n_rows, t_count = x.shape
    clnc = _clnc_table(window)
    sym = np.empty(t_count, dtype=np.int64)
    use = np.empty(t_count, dtype=np.bool_)
    for r in range(n_rows):
        if not _symbols(x[r], ok[r], quantum, sym, use):
            return r
        ids, k = _dense_ids(sym, use)
        counts = np.zeros(max(k, 1), dtype=np.int64)
        lo = 0
        hi = 0
        n = 0
        occupied = 0
        total = 0.0
        comp = 0.0
        for t in range(t_count):
            new_lo, new_hi = _window_bounds(t, t_count, offset, window)
            while lo < new_lo or hi < new_hi:
                j, step, lo, hi = _next_sample(lo, hi, new_lo, new_hi)
                i = ids[j]
                if i >= 0:
                    d, occ = _tally(counts, i, step, clnc)
                    total, comp = _neumaier(total, comp, d)
                    occupied += occ
                    n += step
            if n == 0:
                out[r, t] = np.nan
            else:
                h = math.log(n) - (total + comp) / n
                if miller_madow:
                    h += (occupied - 1) / (2.0 * n)
                out[r, t] = max(h, 0.0)
    return -1


@njit(cache=True)
def _mi_rows(x, y, ok_in, quantum, window, offset, miller_madow, out):
    """Windowed MI between rows of `x` and `y` (S, T) over the samples where both are usable; returns the
    first row whose symbols overflow, or -1."""
    n_rows, t_count = x.shape
    clnc = _clnc_table(window)
    sym_x = np.empty(t_count, dtype=np.int64)
    sym_y = np.empty(t_count, dtype=np.int64)
    use_x = np.empty(t_count, dtype=np.bool_)
    ok = np.empty(t_count, dtype=np.bool_)
    joint_sym = np.zeros(t_count, dtype=np.int64)
    for r in range(n_rows):
        if not (
            _symbols(x[r], ok_in[r], quantum, sym_x, use_x) and _symbols(y[r], ok_in[r], quantum, sym_y, ok)
        ):
            return r
        for t in range(t_count):
            ok[t] = ok[t] and use_x[t]
        ix, kx = _dense_ids(sym_x, ok)
        iy, ky = _dense_ids(sym_y, ok)
        for t in range(t_count):
            joint_sym[t] = ix[t] * ky + iy[t] if ok[t] else 0
        ij, kj = _dense_ids(joint_sym, ok)
        cx = np.zeros(max(kx, 1), dtype=np.int64)
        cy = np.zeros(max(ky, 1), dtype=np.int64)
        cj = np.zeros(max(kj, 1), dtype=np.int64)
        lo = 0
        hi = 0
        n = 0
        occ_x = 0
        occ_y = 0
        occ_j = 0
        # Keep sum(cxy ln cxy) - sum(cx ln cx) - sum(cy ln cy) as one compensated sum: MI = ln N + that / N.
        total = 0.0
        comp = 0.0
        for t in range(t_count):
            new_lo, new_hi = _window_bounds(t, t_count, offset, window)
            while lo < new_lo or hi < new_hi:
                j, step, lo, hi = _next_sample(lo, hi, new_lo, new_hi)
                if ok[j]:
                    da, occ_a = _tally(cx, ix[j], step, clnc)
                    db, occ_b = _tally(cy, iy[j], step, clnc)
                    dc, occ_c = _tally(cj, ij[j], step, clnc)
                    total, comp = _neumaier(total, comp, dc - da - db)
                    occ_x += occ_a
                    occ_y += occ_b
                    occ_j += occ_c
                    n += step
            if n == 0:
                out[r, t] = np.nan
            else:
                mi = math.log(n) + (total + comp) / n
                if miller_madow:
                    mi += (occ_x + occ_y - occ_j - 1) / (2.0 * n)
                out[r, t] = max(mi, 0.0)
    return -1


@njit(cache=True)
def _mean_rows(x, ok, window, offset, out):
    n_rows, t_count = x.shape
    for r in range(n_rows):
        lo = 0
        hi = 0
        n = 0
        total = 0.0
        comp = 0.0
        for t in range(t_count):
            new_lo, new_hi = _window_bounds(t, t_count, offset, window)
            while lo < new_lo or hi < new_hi:
                j, step, lo, hi = _next_sample(lo, hi, new_lo, new_hi)
                if ok[r, j]:
                    total, comp = _neumaier(total, comp, step * x[r, j])
                    n += step
            if n == 0:
                total = 0.0  # an empty window restarts the sum exactly
                comp = 0.0
                out[r, t] = np.nan
            else:
                out[r, t] = (total + comp) / n


@njit(cache=True)
def _majority_rows(x, ok, samples, out):
    """More than half of the consecutive differences (between successive valid samples) in the trailing window
    are negative. Exact integer counting with prefix sums: O(T)."""
    n_rows, t_count = x.shape
    for r in range(n_rows):
        neg = np.zeros(t_count, dtype=np.int64)  # 1 where x[t] < previous valid sample
        cum_neg = np.zeros(t_count + 1, dtype=np.int64)
        cum_valid = np.zeros(t_count + 1, dtype=np.int64)
        next_valid = np.full(t_count + 1, t_count, dtype=np.int64)
        have_prev = False
        prev = 0.0
        for t in range(t_count):
            if ok[r, t]:
                if have_prev and x[r, t] < prev:
                    neg[t] = 1
                prev = x[r, t]
                have_prev = True
            cum_neg[t + 1] = cum_neg[t] + neg[t]
            cum_valid[t + 1] = cum_valid[t] + (1 if ok[r, t] else 0)
        for t in range(t_count - 1, -1, -1):
            next_valid[t] = t if ok[r, t] else next_valid[t + 1]
        for t in range(t_count):
            lo = max(0, t - samples + 1)
            n_valid = cum_valid[t + 1] - cum_valid[lo]
            if n_valid < 2:
                out[r, t] = False
                continue
            # The first valid sample of the window differs from one outside it: not this window's difference.
            negatives = cum_neg[t + 1] - cum_neg[lo] - neg[next_valid[lo]]
            out[r, t] = 2 * negatives > n_valid - 1


@njit(cache=True)
def _slope_rows(x, ok, samples, out):
    """Least-squares slope over the trailing window's valid samples is negative.

    Computed per window in local coordinates (times relative to t, values relative to the window's first valid
    sample) so that a flat stretch gives exactly 0, never a rounding-error sign: O(T * samples)."""
    n_rows, t_count = x.shape
    for r in range(n_rows):
        for t in range(t_count):
            lo = max(0, t - samples + 1)
            n = 0
            sum_tau = 0.0
            first = 0.0
            for i in range(lo, t + 1):
                if ok[r, i]:
                    if n == 0:
                        first = x[r, i]
                    n += 1
                    sum_tau += i - t
            if n < 2:
                out[r, t] = False
                continue
            mean_tau = sum_tau / n
            num = 0.0
            for i in range(lo, t + 1):
                if ok[r, i]:
                    num += ((i - t) - mean_tau) * (x[r, i] - first)
            out[r, t] = num < 0.0


# ------------------------------------------------------------------------------------------------------------
# Public functions.


def windowed_entropy(
    x: np.ndarray,
    window: int,
    quantum: float,
    *,
    mode: WindowMode = "centered",
    valid: np.ndarray | None = None,
    estimator: Estimator = "plugin",
) -> np.ndarray:
    """Shannon entropy (nats) of the quantized samples in each sample's window; NaN where none is unmasked.

    x: (T,) or (T, S) float; valid: optional (T,) or (T, S) bool mask (False = masked, as is NaN).
    Returns float64 of x's shape. Plug-in values lie in [0, ln(window)].
    """
    window = _check_window(window)
    quantum = _check_quantum(quantum)
    rows, one_d = _rows(x, "windowed_entropy")
    ok = _valid_rows(valid, (rows.shape[1], rows.shape[0]), "windowed_entropy")
    return _shape_out(_entropy_of(rows, ok, window, quantum, mode, estimator, one_d), one_d)


def entropy_of_rows(
    rows: np.ndarray,
    window: int,
    quantum: float,
    *,
    mode: WindowMode = "centered",
    estimator: Estimator = "plugin",
) -> np.ndarray:
    """`windowed_entropy` of S signals stored as rows, (S, T) float64 (NaN = masked) in and out: for callers
    that keep many signals in that layout (no transposes)."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    ok = np.ones(rows.shape, dtype=np.bool_)
    return _entropy_of(rows, ok, _check_window(window), _check_quantum(quantum), mode, estimator, False)


def _entropy_of(rows, ok, window, quantum, mode, estimator, one_d) -> np.ndarray:
    offset = _window_offset(window, mode)
    mm = _check_estimator(estimator)
    out = np.empty(rows.shape, dtype=np.float64)
    if rows.size:
        _raise_on_overflow(
            _entropy_rows(rows, ok, quantum, window, offset, mm, out), "windowed_entropy", one_d
        )
    return out


def windowed_mutual_information(
    x: np.ndarray,
    y: np.ndarray,
    window: int,
    quantum: float,
    *,
    mode: WindowMode = "centered",
    valid: np.ndarray | None = None,
    estimator: Estimator = "plugin",
) -> np.ndarray:
    """Mutual information (nats) between quantized x and y in each sample's window, column by column.

    x, y: same shape, (T,) or (T, S). Only pairs whose two samples are unmasked count. Returns float64 of x's
    shape, >= 0 (both estimators are clipped at 0); NaN where the window holds no such pair.
    """
    window = _check_window(window)
    quantum = _check_quantum(quantum)
    if np.shape(x) != np.shape(y):
        raise GfvlaError(
            f"windowed_mutual_information: x has shape {np.shape(x)} but y has {np.shape(y)}; "
            "pass signals of the same shape"
        )
    name = "windowed_mutual_information"
    xs, one_d = _rows(x, name)
    ys, _ = _rows(y, name)
    ok = _valid_rows(valid, (xs.shape[1], xs.shape[0]), name)
    return _shape_out(_mi_of(xs, ys, ok, window, quantum, mode, estimator, one_d), one_d)


def mutual_information_of_rows(
    x_rows: np.ndarray,
    y_rows: np.ndarray,
    window: int,
    quantum: float,
    *,
    mode: WindowMode = "centered",
    estimator: Estimator = "plugin",
) -> np.ndarray:
    """`windowed_mutual_information` of signal pairs stored as rows, (S, T) float64 each, (S, T) out."""
    xs = np.ascontiguousarray(x_rows, dtype=np.float64)
    ys = np.ascontiguousarray(y_rows, dtype=np.float64)
    if xs.shape != ys.shape:
        raise GfvlaError(
            f"windowed_mutual_information: x has shape {xs.shape} but y has {ys.shape}; "
            "pass signals of the same shape"
        )
    ok = np.ones(xs.shape, dtype=np.bool_)
    return _mi_of(xs, ys, ok, _check_window(window), _check_quantum(quantum), mode, estimator, False)


def _mi_of(xs, ys, ok, window, quantum, mode, estimator, one_d) -> np.ndarray:
    offset = _window_offset(window, mode)
    mm = _check_estimator(estimator)
    out = np.empty(xs.shape, dtype=np.float64)
    if xs.size:
        _raise_on_overflow(
            _mi_rows(xs, ys, ok, quantum, window, offset, mm, out), "windowed_mutual_information", one_d
        )
    return out


def windowed_mean(
    x: np.ndarray,
    window: int,
    mode: WindowMode = "centered",
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """Mean of the unmasked samples in each sample's window (same windows as the entropy); NaN where none."""
    window = _check_window(window)
    rows, one_d = _rows(x, "windowed_mean")
    ok = _valid_rows(valid, (rows.shape[1], rows.shape[0]), "windowed_mean")
    return _shape_out(_mean_of(rows, ok, window, mode), one_d)


def mean_of_rows(rows: np.ndarray, window: int, mode: WindowMode = "centered") -> np.ndarray:
    """`windowed_mean` of signals stored as rows, (S, T) float64 (NaN = masked) in and out."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    return _mean_of(rows, np.ones(rows.shape, dtype=np.bool_), _check_window(window), mode)


def _mean_of(rows, ok, window, mode) -> np.ndarray:
    offset = _window_offset(window, mode)
    ok = ok & np.isfinite(rows)
    out = np.empty(rows.shape, dtype=np.float64)
    if rows.size:
        _mean_rows(rows, ok, window, offset, out)
    return out


def is_decreasing(x: np.ndarray, samples: int = 20, rule: TrendRule = "majority") -> np.ndarray:
    """Whether the signal is decreasing over the `samples` most recent samples ending at t (t-samples+1..t,
    truncated at the start). NaN samples are skipped.

    rule "majority": more than half of the consecutive differences between successive non-NaN samples are
    negative (20 samples: at least 10 of 19). "slope": the least-squares slope is negative. False where the
    window holds fewer than 2 non-NaN samples. Returns bool of x's shape.

    Cost: "majority" is O(T), exact integer prefix counts. "slope" is O(T * samples) (samples is the small
    fixed trend length, never the entropy window): it is evaluated per window in local coordinates so that a
    flat stretch (exactly equal values) has slope exactly 0 and is never called decreasing by rounding noise,
    which a prefix-sum slope cannot guarantee.
    """
    samples = _check_window(samples)
    if rule not in ("majority", "slope"):
        raise GfvlaError(f"trend rule {rule!r} is not one of ['majority', 'slope']; pick one")
    rows, one_d = _rows(x, "is_decreasing")
    return _shape_out(_decreasing_of(rows, samples, rule), one_d)


def decreasing_of_rows(rows: np.ndarray, samples: int = 20, rule: TrendRule = "majority") -> np.ndarray:
    """`is_decreasing` of signals stored as rows, (S, T) float64 in, (S, T) bool out."""
    samples = _check_window(samples)
    if rule not in ("majority", "slope"):
        raise GfvlaError(f"trend rule {rule!r} is not one of ['majority', 'slope']; pick one")
    return _decreasing_of(np.ascontiguousarray(rows, dtype=np.float64), samples, rule)


def _decreasing_of(rows, samples, rule) -> np.ndarray:
    ok = np.isfinite(rows)
    out = np.zeros(rows.shape, dtype=np.bool_)
    if rows.size:
        if rule == "majority":
            _majority_rows(rows, ok, samples, out)
        else:
            _slope_rows(rows, ok, samples, out)
    return out


# The incremental kernels' building blocks, for the stream that keeps the same sums one frame at a time
# (`gfvla_data.streaming`): the same table and the same compensated addition give the same values.
clnc_table = _clnc_table
neumaier_add = _neumaier
