"""How the reproduction's Markdown tables write a number: fixed digits, "-" for none."""

from __future__ import annotations

import numpy as np


def number(v, digits: int = 3) -> str:
    """`v` with `digits` decimals; "-" for None, NaN and infinities."""
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{digits}f}"
