"""Windowed entropy / MI / mean / trend kernels against per-window library references (scipy, sklearn, numpy)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
from sklearn.metrics import mutual_info_score

from gfvla_data import infotheory as it
from gfvla_data.errors import GfvlaError

TOL = 1e-9
Q = 0.01


# ----------------------------------------------------------------------------------------------- references


def bounds(t: int, length: int, window: int, mode: str) -> tuple[int, int]:
    if mode == "centered":
        return max(0, t - window // 2), min(length, t - window // 2 + window)
    return max(0, t - window + 1), t + 1


def symbols(x: np.ndarray, valid: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    q = it.quantize(x, Q)
    ok = q != it.MASKED
    if valid is not None:
        ok &= valid
    return q, ok


def ref_entropy(x, window, mode, valid=None, estimator="plugin"):
    q, ok = symbols(x, valid)
    out = np.full(len(x), np.nan)
    for t in range(len(x)):
        lo, hi = bounds(t, len(x), window, mode)
        v = q[lo:hi][ok[lo:hi]]
        if len(v) == 0:
            continue
        _, counts = np.unique(v, return_counts=True)
        h = scipy.stats.entropy(counts)
        if estimator == "miller_madow":
            h += (len(counts) - 1) / (2 * len(v))
        out[t] = h
    return out


def ref_mi(x, y, window, mode, valid=None, estimator="plugin"):
    qx, okx = symbols(x, valid)
    qy, oky = symbols(y, valid)
    ok = okx & oky
    out = np.full(len(x), np.nan)
    for t in range(len(x)):
        lo, hi = bounds(t, len(x), window, mode)
        m = ok[lo:hi]
        a, b = qx[lo:hi][m], qy[lo:hi][m]
        if len(a) == 0:
            continue
        if estimator == "plugin":
            out[t] = mutual_info_score(a, b)
        else:
            n = len(a)

            def h(v, n=n):
                _, c = np.unique(v, axis=0, return_counts=True)
                return scipy.stats.entropy(c) + (len(c) - 1) / (2 * n)

            out[t] = max(0.0, h(a) + h(b) - h(np.stack([a, b], axis=1)))
    return out


def ref_mean(x, window, mode, valid=None):
    ok = np.isfinite(x) if valid is None else np.isfinite(x) & valid
    out = np.full(len(x), np.nan)
    for t in range(len(x)):
        lo, hi = bounds(t, len(x), window, mode)
        v = x[lo:hi][ok[lo:hi]]
        if len(v):
            out[t] = v.mean()
    return out


def ref_decreasing(x, samples, rule):
    out = np.zeros(len(x), dtype=bool)
    for t in range(len(x)):
        lo = max(0, t - samples + 1)
        idx = np.arange(lo, t + 1)
        keep = np.isfinite(x[lo : t + 1])
        idx, v = idx[keep], x[lo : t + 1][keep]
        if len(v) < 2:
            continue
        if rule == "majority":
            out[t] = np.sum(np.diff(v) < 0) > (len(v) - 1) / 2
        else:  # exact rational arithmetic: the sign of the true least-squares slope
            ts = [Fraction(int(i)) for i in idx]
            vs = [Fraction(float(a)) for a in v]
            tm, vm = sum(ts) / len(ts), sum(vs) / len(vs)
            out[t] = sum((a - tm) * (b - vm) for a, b in zip(ts, vs)) < 0
    return out


def close(a, b, tol=TOL):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b)), "NaN pattern differs"
    m = ~np.isnan(a)
    err = np.max(np.abs(a[m] - b[m])) if m.any() else 0.0
    assert err <= tol, f"max abs error {err:.3g} > {tol}"


# ----------------------------------------------------------------------------------------------- signals

rng = np.random.default_rng(1234)
T = 90
_t = np.arange(T)
SIGNALS = {
    "random": rng.normal(0, 0.03, T),
    "ramp": 0.002 * _t,
    "constant": np.full(T, 0.123),
    "step": np.where(_t < T // 2, 0.05, 0.2),
    "sinusoid": 0.05 * np.sin(_t / 5.0),
    "masked": np.where((_t % 7 == 0) | ((_t > 30) & (_t < 52)), np.nan, rng.normal(0, 0.02, T)),
}
PARTNER = {k: v + rng.normal(0, 0.01, T) for k, v in SIGNALS.items()}


@pytest.mark.parametrize("mode", ["centered", "causal"])
@pytest.mark.parametrize("window", [1, 2, 15, 30, 200])
def test_entropy_matches_scipy(window, mode):
    stack = np.stack(list(SIGNALS.values()), axis=1)
    got = it.windowed_entropy(stack, window, Q, mode=mode)
    assert got.shape == stack.shape and got.dtype == np.float64
    for s, x in enumerate(SIGNALS.values()):
        close(got[:, s], ref_entropy(x, window, mode))
    # A 1-D signal gives the same values as its column.
    close(it.windowed_entropy(SIGNALS["random"], window, Q, mode=mode), got[:, 0])


@pytest.mark.parametrize("mode", ["centered", "causal"])
@pytest.mark.parametrize("window", [2, 30, 200])
def test_mutual_information_matches_sklearn(window, mode):
    xs = np.stack(list(SIGNALS.values()), axis=1)
    ys = np.stack(list(PARTNER.values()), axis=1)
    ys[::11, 0] = np.nan  # the pair mask: x valid, y masked
    got = it.windowed_mutual_information(xs, ys, window, Q, mode=mode)
    for s in range(xs.shape[1]):
        close(got[:, s], ref_mi(xs[:, s], ys[:, s], window, mode))


@pytest.mark.parametrize("mode", ["centered", "causal"])
def test_miller_madow_matches_reference(mode):
    xs = np.stack([SIGNALS["random"], SIGNALS["masked"], SIGNALS["step"]], axis=1)
    ys = np.stack([PARTNER["random"], PARTNER["masked"], PARTNER["step"]], axis=1)
    h = it.windowed_entropy(xs, 20, Q, mode=mode, estimator="miller_madow")
    mi = it.windowed_mutual_information(xs, ys, 20, Q, mode=mode, estimator="miller_madow")
    for s in range(xs.shape[1]):
        close(h[:, s], ref_entropy(xs[:, s], 20, mode, estimator="miller_madow"))
        close(mi[:, s], ref_mi(xs[:, s], ys[:, s], 20, mode, estimator="miller_madow"))


def test_valid_mask_argument_equals_nan_masking():
    x = SIGNALS["random"].copy()
    valid = rng.random(T) > 0.3
    with_mask = it.windowed_entropy(x, 12, Q, valid=valid)
    as_nan = it.windowed_entropy(np.where(valid, x, np.nan), 12, Q)
    close(with_mask, as_nan, tol=0)
    close(with_mask, ref_entropy(x, 12, "centered", valid=valid))
    y = PARTNER["random"]
    close(it.windowed_mutual_information(x, y, 12, Q, valid=valid), ref_mi(x, y, 12, "centered", valid=valid))
    # A (T, S) mask applies per column.
    stack = np.stack([x, x], axis=1)
    per_col = np.stack([valid, np.ones(T, bool)], axis=1)
    got = it.windowed_entropy(stack, 12, Q, valid=per_col)
    close(got[:, 0], with_mask, tol=0)
    close(got[:, 1], it.windowed_entropy(x, 12, Q), tol=0)


def test_all_masked_window_is_nan_and_single_sample():
    x = np.full(10, np.nan)
    x[0] = 0.5
    h = it.windowed_entropy(x, 3, Q, mode="causal")
    assert h[0] == 0.0 and h[1] == 0.0 and h[2] == 0.0 and np.all(np.isnan(h[3:]))
    # T = 1.
    assert it.windowed_entropy(np.array([0.3]), 30, Q).tolist() == [0.0]
    assert it.windowed_mutual_information(np.array([0.3]), np.array([0.1]), 30, Q).tolist() == [0.0]
    assert np.isnan(it.windowed_entropy(np.array([np.nan]), 30, Q)[0])


def test_sparse_symbol_range_uses_sorting_path():
    # Symbols spread over ~1e12 values: the dense-table shortcut does not apply.
    x = rng.integers(-(10**12), 10**12, size=200).astype(np.float64)
    x[::3] = x[1::3][: len(x[::3])]  # repeated symbols, so counts are not all 1
    y = np.round(x / 1e11)
    got_h = it.windowed_entropy(x, 25, 1.0)
    got_mi = it.windowed_mutual_information(x, y, 25, 1.0)
    qx, qy = np.floor(x), np.floor(y)
    for t in range(0, 200, 7):
        lo, hi = bounds(t, 200, 25, "centered")
        _, c = np.unique(qx[lo:hi], return_counts=True)
        assert abs(got_h[t] - scipy.stats.entropy(c)) <= TOL
        assert abs(got_mi[t] - mutual_info_score(qx[lo:hi], qy[lo:hi])) <= TOL


def test_extreme_symbol_span_is_handled_and_overflow_refused():
    x = np.array([-(2.0**61) + 2**10, 2.0**61 - 2**10, 0.0, 0.0])
    want = [scipy.stats.entropy(c) for c in ([1, 1], [1, 1, 1], [1, 1, 2], [1, 2])]  # centred windows of 4
    np.testing.assert_allclose(it.windowed_entropy(x, 4, 1.0), want, atol=TOL)
    with pytest.raises(GfvlaError, match="larger quantum"):
        it.windowed_mutual_information(x, np.array([0, 0, 2.0**62, 0]), 4, 1.0)


def test_error_does_not_grow_with_length():
    n = 400_000
    x = np.cumsum(rng.normal(0, 0.004, n))
    y = x + rng.normal(0, 0.01, n)
    h = it.windowed_entropy(x, 30, Q, mode="causal")
    mi = it.windowed_mutual_information(x, y, 30, Q, mode="causal")
    tail = slice(n - 40, n)
    close(h[tail], ref_entropy(x[-70:], 30, "causal")[-40:])
    close(mi[tail], ref_mi(x[-70:], y[-70:], 30, "causal")[-40:])


@pytest.mark.parametrize("mode", ["centered", "causal"])
@pytest.mark.parametrize("window", [1, 2, 9, 200])
def test_windowed_mean_matches_numpy(window, mode):
    for x in SIGNALS.values():
        close(it.windowed_mean(x, window, mode), ref_mean(x, window, mode), tol=1e-12)
    valid = rng.random(T) > 0.5
    x = SIGNALS["sinusoid"]
    close(it.windowed_mean(x, window, mode, valid), ref_mean(x, window, mode, valid), tol=1e-12)


@pytest.mark.parametrize("rule", ["majority", "slope"])
@pytest.mark.parametrize("samples", [2, 5, 20])
def test_is_decreasing_matches_reference(rule, samples):
    for name, x in SIGNALS.items():
        got = it.is_decreasing(x, samples, rule)
        assert got.dtype == np.bool_
        np.testing.assert_array_equal(got, ref_decreasing(x, samples, rule), err_msg=name)


def test_is_decreasing_rules_on_shapes():
    flat = np.full(50, 0.1)
    assert not it.is_decreasing(flat, 20, "majority").any()
    assert not it.is_decreasing(flat, 20, "slope").any()
    down = -np.arange(50.0)
    for rule in ("majority", "slope"):
        got = it.is_decreasing(down, 20, rule)
        assert not got[0] and got[1:].all()  # fewer than 2 samples at t=0
    # 20 samples: 10 of 19 differences negative is "decreasing", 9 is not.
    ten = np.array([0.0] + [1, -1] * 9 + [-1.0]).cumsum()  # 19 diffs: 9 up, 10 down
    nine = np.array([0.0] + [1, -1] * 9 + [1.0]).cumsum()
    assert it.is_decreasing(ten, 20)[-1] and not it.is_decreasing(nine, 20)[-1]
    # NaN samples are skipped: the differences bridge them.
    gappy = np.array([5.0, np.nan, 4.0, np.nan, np.nan, 3.0])
    assert it.is_decreasing(gappy, 6)[-1]
    assert not it.is_decreasing(np.array([np.nan, 1.0, np.nan]), 20).any()
    two_d = np.stack([down, -down], axis=1)
    got = it.is_decreasing(two_d, 5)
    assert got.shape == (50, 2) and got[10, 0] and not got[10, 1]


def test_quantize():
    q = it.quantize(np.array([0.0, 0.0149, -0.0001, np.nan, np.inf, 0.05]), Q)
    assert q.dtype == np.int64
    assert q[:3].tolist() == [0, 1, -1] and q[3] == it.MASKED and q[4] == it.MASKED
    assert q[5] == math.floor(0.05 / Q)


@pytest.mark.parametrize(
    "call",
    [
        lambda: it.windowed_entropy(np.zeros(5), 0, Q),
        lambda: it.windowed_entropy(np.zeros(5), 2.5, Q),
        lambda: it.windowed_entropy(np.zeros(5), 3, 0.0),
        lambda: it.windowed_entropy(np.zeros(5), 3, Q, mode="future"),
        lambda: it.windowed_entropy(np.zeros(5), 3, Q, estimator="jackknife"),
        lambda: it.windowed_entropy(np.zeros((2, 2, 2)), 3, Q),
        lambda: it.windowed_entropy(np.zeros(5), 3, Q, valid=np.ones(4, bool)),
        lambda: it.windowed_entropy(np.zeros(5), 3, Q, valid=np.ones(5)),
        lambda: it.windowed_entropy(np.array([1e30]), 3, Q),
        lambda: it.windowed_mutual_information(np.zeros(5), np.zeros(6), 3, Q),
        lambda: it.is_decreasing(np.zeros(5), 20, "steep"),
        lambda: it.quantize(np.zeros(5), -1.0),
    ],
)
def test_bad_arguments_raise_gfvla_error(call):
    with pytest.raises(GfvlaError):
        call()


def test_numba_cache_is_used_by_a_new_process():
    """Kernels compiled once load from gfvla_data/__pycache__ in later processes (editable install)."""
    root = Path(it.__file__).resolve().parent.parent
    assert (root / "pyproject.toml").exists(), "gfvla_data is not imported from the working tree"
    code = (
        "import json, numpy as np; from gfvla_data import infotheory as it;"
        "it.windowed_entropy(np.zeros(4), 2, 0.01);"
        "s = it._entropy_rows.stats;"
        "print(json.dumps([sum(s.cache_hits.values()), sum(s.cache_misses.values())]))"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    for _ in range(2):  # the first run may compile and save; the second must load
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
        )
        assert out.returncode == 0, out.stderr
    hits, misses = json.loads(out.stdout.strip().splitlines()[-1])
    assert hits >= 1 and misses == 0
