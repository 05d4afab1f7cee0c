"""The compiled helpers of boundary refinement give numpy's numbers exactly (refined boundaries depend on
comparisons of these numbers, so "close" is not enough)."""

from __future__ import annotations

import numpy as np
import pytest

from gfvla_data.boundaries import _rests_inside, _window_spread
from gfvla_data.motion_fit import noise_sigma
from gfvla_data.numpy_sum import pairwise_sum


def test_pairwise_sum_is_numpys_sum():
    rng = np.random.default_rng(0)
    for n in [*range(0, 300), 1000, 8192, 8193, 20_000]:
        x = rng.normal(size=n) * 10.0 ** rng.uniform(-3, 3)
        assert pairwise_sum(x) == float(np.sum(x)), n


def _spread_reference(seg: np.ndarray, h2: int) -> np.ndarray:
    win = np.lib.stride_tricks.sliding_window_view(seg, 2 * h2 + 1, axis=0)  # (n, A, span)
    return np.linalg.norm(win - win.mean(axis=2, keepdims=True), axis=1).max(axis=1)


@pytest.mark.parametrize("axes", [2, 3])
def test_window_spread_is_the_numpy_expression(axes):
    rng = np.random.default_rng(axes)
    pos = np.cumsum(rng.normal(0.0, 0.003, (400, 5, axes)), axis=0)
    pos[rng.random(400) < 0.03, 2] = np.nan
    for h2 in (1, 3, 5, 8):
        seg = pos[17:350, 2]  # a strided view, as refinement passes it
        np.testing.assert_array_equal(_window_spread(seg, h2), _spread_reference(seg, h2))


def test_noise_sigma_is_the_robust_spread_of_second_differences():
    rng = np.random.default_rng(3)
    seg = rng.normal(0.0, 0.002, (60, 3)) + np.linspace(0, 0.3, 60)[:, None]
    seg[[4, 30]] = np.nan
    ok = seg[np.all(np.isfinite(seg), axis=1)]
    d2 = ok[2:] - 2 * ok[1:-1] + ok[:-2]
    assert noise_sigma(seg) == float(1.4826 * np.median(np.abs(d2)) / np.sqrt(6.0))
    assert np.isnan(noise_sigma(seg[:5]))  # fewer than five finite rows


def test_rests_inside_a_motion_are_the_quiet_stretches_between_moves():
    t = np.arange(120, dtype=np.float64)
    x = np.where(t < 40, t, np.where(t < 70, 40.0, t - 30.0)) * 0.01  # moves, rests 30 frames, moves on
    seg = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    # Quiet centres (all 11 frames of their window at rest, frames 40..70): 45..65. Their windows cover
    # 40..70; the rest is that span less one frame at each end (the frames next to the motion are left to the fits).
    rests = _rests_inside(seg, 5, 0.005)
    assert rests.tolist() == [[41, 70]]
    assert _rests_inside(seg[:60], 5, 0.005).tolist() == []  # the rest reaches the end: no motion after it
