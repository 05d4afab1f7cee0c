"""numpy's order of summation in numba: a compiled sum that equals `np.sum` of a 1-D float64 array exactly,
for kernels whose results are compared with thresholds and must not depend on the rounding of a different order."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _block_sum(v, lo, n):  # pragma: no cover - compiled
    """numpy's sum of at most 128 values v[lo:lo + n]: eight running sums, then added pairwise."""
    if n < 8:
        s = 0.0
        for i in range(n):
            s += v[lo + i]
        return s
    r = v[lo : lo + 8].copy()
    i = 8
    while i < n - n % 8:
        for j in range(8):
            r[j] += v[lo + i + j]
        i += 8
    s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        s += v[lo + i]
        i += 1
    return s


@njit(cache=True)
def pairwise_sum(v):  # pragma: no cover - compiled
    """Sum of the 1-D array v in numpy's order, so that it equals np.sum exactly: numpy adds up buffers of
    8192 values one after the other, each summed pairwise (see `_pairwise_run`)."""
    total = _pairwise_run(v[:8192])
    for c in range(8192, len(v), 8192):
        total += _pairwise_run(v[c : c + 8192])
    return total


@njit(cache=True)
def _pairwise_run(v):  # pragma: no cover - compiled
    """numpy's pairwise sum of a 1-D array: blocks of at most 128 values, longer runs halved (at a multiple of
    eight) and the halves added. Written with an explicit stack (numba's cache cannot hold a recursive
    function)."""
    lo_stack = np.empty(256, dtype=np.int64)
    n_stack = np.empty(256, dtype=np.int64)
    join = np.zeros(256, dtype=np.bool_)  # True: add the two values the halves left
    values = np.empty(256)
    top, vtop = 0, 0
    lo_stack[0], n_stack[0] = 0, len(v)
    while top >= 0:
        lo, n, j = lo_stack[top], n_stack[top], join[top]
        top -= 1
        if j:
            values[vtop - 2] = values[vtop - 2] + values[vtop - 1]
            vtop -= 1
        elif n <= 128:
            values[vtop] = _block_sum(v, lo, n)
            vtop += 1
        else:
            n2 = n // 2
            n2 -= n2 % 8
            # Popped in reverse: the first half, then the second, then their sum.
            lo_stack[top + 1], n_stack[top + 1], join[top + 1] = 0, 0, True
            lo_stack[top + 2], n_stack[top + 2], join[top + 2] = lo + n2, n - n2, False
            lo_stack[top + 3], n_stack[top + 3], join[top + 3] = lo, n2, False
            top += 3
    return values[0]
