"""Dead-band (hysteresis) quantization: keeps a static but noisy coordinate on one symbol.

Plug-in MI over a short window is exactly H(object) whenever the hand moves monotonically and the object's
symbol changes at all, so a single noise-induced flicker of a resting block across a 1 cm bin edge reads as
Coupled-Motion. A dead band of `margin` metres around the current bin removes those flickers: the symbol
changes only when the coordinate goes more than `margin` past the bin's edge. Real motion shifts the symbol
sequence of every entity by the same lag, so co-movement (the MI the paper wants) is kept. `margin = 0` is
plain `floor(x / quantum)`.

`snap_rows` returns coordinates at bin centres, so that the windowed estimators' own `floor(x / quantum)`
recovers the dead-band symbols exactly.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _deadband_rows(x, quantum, margin, out):  # pragma: no cover - compiled
    s_count, t_count = x.shape
    for r in range(s_count):
        have = False
        sym = 0.0
        for t in range(t_count):
            v = x[r, t]
            if not np.isfinite(v):
                out[r, t] = np.nan
                continue
            c = np.floor(v / quantum)
            if not have:
                sym = c
                have = True
            elif c > sym:
                if v >= (sym + 1.0) * quantum + margin:
                    sym = np.floor((v - margin) / quantum)
            elif c < sym:
                if v < sym * quantum - margin:
                    sym = np.floor((v + margin) / quantum)
            out[r, t] = (sym + 0.5) * quantum


def snap_rows(rows: np.ndarray, quantum: float, margin: float) -> np.ndarray:
    """Dead-band quantize signals stored as rows, (S, T) in and out, each row along T; bin-centre values out
    (NaN stays NaN)."""
    if margin < 0:
        raise ValueError(f"dead-band margin must be >= 0, got {margin}")
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    out = np.empty_like(rows)
    _deadband_rows(rows, float(quantum), float(margin), out)
    return out
