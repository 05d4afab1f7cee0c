"""Run every benchmark script in this folder, one after another, and report which missed its target."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

here = Path(__file__).parent
failed = []
for script in sorted(here.glob("bench_*.py")):
    print(f"\n=== {script.name} ===", flush=True)
    if subprocess.run([sys.executable, str(script)]).returncode != 0:
        failed.append(script.name)
print("\nbenchmarks that missed a target:", ", ".join(failed) if failed else "none")
sys.exit(1 if failed else 0)
