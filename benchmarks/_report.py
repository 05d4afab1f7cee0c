"""The headline figures of a benchmark, one JSON line each, for `benchmarks/run_all.py` (`make bench`), which
collects them into the results table of docs/benchmarks.md. Outside run_all (no GFVLA_BENCH_RESULTS in the
environment) `record` does nothing: the script's own printed lines are its report."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path


def record(measure: str, value: str, target: str = "", met: bool | None = None) -> None:
    """One row of the results table: what was measured, its value as printed, its target, whether it was met."""
    path = os.environ.get("GFVLA_BENCH_RESULTS")
    if not path:
        return
    row = {"bench": Path(sys.argv[0]).name, "measure": measure, "value": value, "target": target, "met": met}
    with open(path, "a") as f:
        f.write(json.dumps(row) + "\n")
