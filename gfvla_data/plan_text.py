"""The plan as text: one numbered line per behaviour-tree step, as the `plan` language row and the viewer show it."""

from __future__ import annotations

import json
from typing import Any

import numpy as np


def _compact(value: Any) -> str:
    return json.dumps(
        value,
        default=lambda v: v.tolist() if isinstance(v, (np.generic, np.ndarray)) else str(v),
        separators=(",", ":"),
    )


def plan_text(plan: dict) -> str:
    """A readable rendering of a gfvla.plan/1 dict: one numbered line per step, `node(param): reason`."""
    lines = []
    for i, step in enumerate(plan.get("steps", []), 1):
        if not isinstance(step, dict):
            lines.append(f"{i}. {step}")
            continue
        param = step.get("param")
        if isinstance(param, dict):  # gfvla.plan/1: {"left": ..., "right": ...}
            param = ", ".join(
                f"{k}={v if isinstance(v, str) or v is None else _compact(v)}" for k, v in param.items()
            )
        elif param is not None and not isinstance(param, str):
            param = _compact(param)
        head = f"{step.get('node', '?')}({param})" if param else str(step.get("node", "?"))
        reason = step.get("reason")
        lines.append(f"{i}. {head}" + (f": {reason}" if reason else ""))
    return "\n".join(lines) if lines else _compact(plan)
