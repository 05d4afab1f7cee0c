"""How many recorded trials convert with the default stamp tolerance: `gfvla sim record-trials` then
`gfvla convert trials`, as a user runs them, on trials of several tasks.

The recorder stamps every stream with its own clock (an offset and Gaussian jitter, `record_trials.StreamClock`),
so a message's header stamp now and then lies a millisecond or two behind the one logged before it. Prints, of
the recorded trials, (1) how many the conversion turned into episodes with the defaults (target: all of them),
(2) the strict figure beside it: how many had every stream already in stamp order (those a converter that
refuses any stamp out of order keeps), and (3) the largest step back. Cameras are recorded at 32x24 and left out
of the conversion (`recipes/gfvla_sim_trials_no_cameras.yaml`): the figure is about stamps, not images. Exits 1
if a trial is not converted.

    taskset -c 1 .venv/bin/python benchmarks/bench_trial_stamps.py [--trials 200] [--tasks single_hand_move ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _report import record

ROOT = Path(__file__).resolve().parents[1]
TASKS = ("single_hand_move", "tower_square", "letter_L", "spatial_next_to")


def gfvla(*argv: str) -> subprocess.CompletedProcess:
    """`gfvla ARGV` as a user runs it; stops the benchmark with the command's own error on failure."""
    cmd = [sys.executable, "-m", "gfvla_cli", *argv]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env={**os.environ, "MUJOCO_GL": "egl"})
    if r.returncode != 0:
        sys.exit(f"{' '.join(argv[:3])} failed ({r.returncode}): {r.stderr.strip().splitlines()[-1:]}")
    return r


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=200, help="trials in all, split evenly over the tasks")
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument(
        "--keep", type=Path, default=None, help="a new folder to keep the trials and the dataset in"
    )
    args = ap.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="gfvla_bench_stamps_"))
    work.mkdir(parents=True, exist_ok=True)
    per = [
        args.trials // len(args.tasks) + (i < args.trials % len(args.tasks)) for i in range(len(args.tasks))
    ]
    t0 = time.perf_counter()
    folders = []
    for task, n in zip(args.tasks, per):
        out = work / "trials" / task
        out.parent.mkdir(exist_ok=True)
        gfvla("sim", "record-trials", "--task", task, "--episodes", str(n), "--width", "32", "--height", "24",
              "--out", str(out))  # fmt: skip
        folders.append(str(out))
        print(f"recorded {n} {task} trials ({time.perf_counter() - t0:.0f} s so far)", flush=True)
    t1 = time.perf_counter()
    data = work / "data"
    r = gfvla("convert", "trials", *folders, "--out", str(data), "--map",
              str(ROOT / "recipes" / "gfvla_sim_trials_no_cameras.yaml"), "--fps", "5", "--no-progress")  # fmt: skip
    t2 = time.perf_counter()
    rep = json.loads(data.with_name(data.name + ".report.json").read_text())
    total, episodes = rep["sources"], rep["episodes"]
    reordered = {row["index"] for row in rep["stamp_order"]}
    worst = max((row["largest_step_back_s"] for row in rep["stamp_order"]), default=0.0)
    strict = episodes - len(reordered)
    print(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "(no warnings)")
    print(f"tasks: {', '.join(f'{t} {n}' for t, n in zip(args.tasks, per))}")
    print(f"converted with the default stamp tolerance: {episodes} of {total}")
    print(f"every stream already in stamp order (strict): {strict} of {total}")
    print(f"streams reordered: {len(rep['stamp_order'])}; largest step back {1e3 * worst:.3f} ms")
    print(f"recording {t1 - t0:.0f} s, conversion {t2 - t1:.0f} s; kept in {work}" if args.keep else "")
    for s in rep["skipped"]:
        print(f"skipped: {s['error']}")
    record("trials converted, default stamp tolerance", f"{episodes} / {total}", f"{total} / {total}",
           episodes == total)  # fmt: skip
    record("trials with every stream in stamp order (strict)", f"{strict} / {total}")
    record("largest header-stamp step back", f"{1e3 * worst:.3f} ms")
    return 0 if episodes == total else 1


if __name__ == "__main__":
    sys.exit(main())
