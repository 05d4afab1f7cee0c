"""LeRobot's per-frame image statistics, computed in one compiled pass that gives the same numbers, bit for bit.

LeRobot's streaming encoder threads update a `RunningQuantileStats` with every frame of every camera
(downsampled to about 160x120): per-channel mean, mean of squares, min, max and a 5000-bin histogram for the
quantiles. In NumPy that is a dozen passes over the frame with the interpreter lock held for much of them: 3
ms per RGB frame, about half the CPU of a trial conversion, and the lock the converting thread waits for.
`CompiledQuantileStats` computes the same per-frame quantities in one numba pass that releases the lock, and
leaves everything else to LeRobot's class (the running update below is LeRobot's, line for line).

Why the numbers are the same (and `tests/conversion/test_image_stats.py` checks it against LeRobot's class):
* integer pixels (uint8, uint16) are exact in float32, so min and max are exact, and each square is rounded once
  in float32 as NumPy rounds it;
* NumPy reduces a C-ordered (N, C) array over axis 0 for C >= 2 by adding the rows in order, in float32: the
  kernel adds them in the same order, in float32; for C == 1 (and for other memory layouts) NumPy sums pairwise, so
  one-channel frames (depth) keep LeRobot's own code (they cost a tenth as much);
* the histogram counts each distinct pixel value once through `np.histogram` itself, weighted by how often it
  occurs, so the bin edges are applied by NumPy's own comparisons;
* rebinning after the range grows (LeRobot loops over 5000 bins in Python) does the same searches in one call.

`replace()` puts the class where LeRobot's encoder thread looks it up (`lerobot.datasets.compute_stats`) and
`restore()` puts LeRobot's back; both are called only by this room's `install()` / `uninstall()`. Since every
input gives the same statistics, LeRobot's other users of the class see no difference while it is installed.
"""

from __future__ import annotations

import sys

import numpy as np
from numba import njit

INTEGER_PIXELS = (np.dtype(np.uint8), np.dtype(np.uint16))


@njit(cache=True, nogil=True)
def _frame_moments(batch, levels):  # pragma: no cover - compiled
    """Per column of an (N, C) integer array: min, max, the float32 sums of values and of squares added row by
    row, and the count of every value below `levels`."""
    n, c = batch.shape
    lo = np.empty(c, np.float32)
    hi = np.empty(c, np.float32)
    s = np.zeros(c, np.float32)
    sq = np.zeros(c, np.float32)
    counts = np.zeros((c, levels), np.int64)
    for j in range(c):
        lo[j] = np.float32(batch[0, j])
        hi[j] = lo[j]
    for i in range(n):
        for j in range(c):
            v = batch[i, j]
            x = np.float32(v)
            if x < lo[j]:
                lo[j] = x
            if x > hi[j]:
                hi[j] = x
            s[j] += x
            sq[j] += x * x
            counts[j, v] += 1
    return lo, hi, s, sq, counts


def _mean_like_numpy(total: np.ndarray, n: int) -> np.ndarray:
    # np.mean divides its float32 sum by an intp count, in float64, into the float32 result
    return np.true_divide(total, np.intp(n), out=total, casting="unsafe")


def _build_class(base: type) -> type:
    class CompiledQuantileStats(base):
        """LeRobot's `RunningQuantileStats` with the per-frame pass compiled for integer images of 2+ channels."""

        def update(self, batch: np.ndarray) -> None:
            batch = batch.reshape(-1, batch.shape[-1])
            if (
                batch.dtype not in INTEGER_PIXELS
                or batch.shape[1] < 2
                or batch.shape[0] == 0
                or not batch.flags.c_contiguous
            ):  # NumPy sums other layouts in another order
                return super().update(batch)
            num_elements, vector_length = batch.shape
            lo, hi, total, total_sq, counts = _frame_moments(batch, 256 if batch.dtype == np.uint8 else 65536)

            if self._count == 0:
                self._mean = _mean_like_numpy(total.copy(), num_elements)
                self._mean_of_squares = _mean_like_numpy(total_sq.copy(), num_elements)
                self._min = lo
                self._max = hi
                self._histograms = [np.zeros(self._num_quantile_bins) for _ in range(vector_length)]
                self._bin_edges = [
                    np.linspace(self._min[i] - 1e-10, self._max[i] + 1e-10, self._num_quantile_bins + 1)
                    for i in range(vector_length)
                ]
            else:
                if vector_length != self._mean.size:
                    raise ValueError(
                        "The length of new vectors does not match the initialized vector length."
                    )
                max_changed = np.any(hi > self._max)
                min_changed = np.any(lo < self._min)
                self._max = np.maximum(self._max, hi)
                self._min = np.minimum(self._min, lo)
                if max_changed or min_changed:
                    self._adjust_histograms()

            self._count += num_elements
            batch_mean = _mean_like_numpy(total, num_elements)
            batch_mean_of_squares = _mean_like_numpy(total_sq, num_elements)
            self._mean += (batch_mean - self._mean) * (num_elements / self._count)
            self._mean_of_squares += (batch_mean_of_squares - self._mean_of_squares) * (
                num_elements / self._count
            )
            for i in range(vector_length):
                values = np.flatnonzero(counts[i])
                hist, _ = np.histogram(
                    values.astype(np.float32), bins=self._bin_edges[i], weights=counts[i, values]
                )
                self._histograms[i] += hist

        def _adjust_histograms(self) -> None:
            for i in range(len(self._histograms)):
                old_edges = self._bin_edges[i]
                old_hist = self._histograms[i]
                padding = (self._max[i] - self._min[i]) * 1e-10
                new_edges = np.linspace(
                    self._min[i] - padding, self._max[i] + padding, self._num_quantile_bins + 1
                )
                old_centers = (old_edges[:-1] + old_edges[1:]) / 2
                occupied = np.flatnonzero(old_hist > 0)
                bin_idx = np.clip(
                    np.searchsorted(new_edges, old_centers[occupied]) - 1, 0, self._num_quantile_bins - 1
                )
                new_hist = np.zeros(self._num_quantile_bins)
                np.add.at(new_hist, bin_idx, old_hist[occupied])  # in bin order, as LeRobot's loop adds
                self._histograms[i] = new_hist
                self._bin_edges[i] = new_edges

    return CompiledQuantileStats


_lerobot: type | None = None  # LeRobot's class, kept when the compiled one first replaces it
_compiled: type | None = None


def compiled_class() -> type:
    """`CompiledQuantileStats` (built once, on LeRobot's own class), installed or not."""
    global _lerobot, _compiled
    if _compiled is None:
        _lerobot = lerobot_class()
        _compiled = _build_class(_lerobot)
    return _compiled


def replace() -> None:
    """Make LeRobot's encoder threads use `CompiledQuantileStats`."""
    from lerobot.datasets import compute_stats

    compute_stats.RunningQuantileStats = compiled_class()


def restore() -> None:
    """LeRobot's own class where its encoder threads look it up."""
    from lerobot.datasets import compute_stats

    compute_stats.RunningQuantileStats = lerobot_class()


def replaced() -> bool:
    """Whether LeRobot looks this part up here now (never imports LeRobot)."""
    compute_stats = sys.modules.get("lerobot.datasets.compute_stats")  # not imported: nothing replaced
    return (
        compute_stats is not None
        and _compiled is not None
        and compute_stats.RunningQuantileStats is _compiled
    )


def lerobot_class() -> type:
    """LeRobot's own `RunningQuantileStats`, installed or not."""
    if _lerobot is not None:
        return _lerobot
    from lerobot.datasets import compute_stats

    return compute_stats.RunningQuantileStats
