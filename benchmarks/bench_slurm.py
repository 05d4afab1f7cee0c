"""What SLURM costs a conversion: `gfvla convert --executor slurm --wait` against `--executor local` on the same
bags, with 1 and 3 workers, on the cluster sbatch reaches (SLURM_CONF), else on the one-node cluster of
`scripts/slurm_cluster.sh`, started for the run and stopped after it.

Synthetic trial bags (tests/fixtures/bagmaker.py, default 32 bags x 1 s) converted without cameras
(recipes/gfvla_sim_trials_no_cameras.yaml), each run a `gfvla` command in a fresh interpreter, as users run it;
the four variants back to back inside each repeat; medians of `--repeats`. A slurm run submits one array task
per chunk (1 worker: one chunk of up to 100 sources; 3 workers: three chunks), the finishing job (aggregation,
validation) and datatrove's two merge-stats jobs; each job pays its own interpreter start and imports, and waits
for the scheduler. Printed per worker count: both wall times, their ratio, and the cluster's overhead per job,
(slurm - local) / jobs submitted. No target: it is the measurement behind the README's scale-out figure.

    .venv/bin/python benchmarks/bench_slurm.py [--bags 32] [--seconds 1] [--repeats 3] [--partition cpu]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _report import record

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
MAP = ROOT / "recipes" / "gfvla_sim_trials_no_cameras.yaml"
GFVLA = str(Path(sys.executable).with_name("gfvla"))
CLUSTER = ROOT / "scripts" / "slurm_cluster.sh"


def make_bags(folder: Path, n: int, seconds: float) -> Path:
    from fixtures.bagmaker import write_trial

    folder.mkdir(parents=True)
    for i in range(n):
        write_trial(folder / f"t{i:03d}.mcap", duration=seconds + 0.01 * i)
    return folder


def convert(bags: Path, out: Path, workers: int, slurm: str | None) -> tuple[float, int]:
    """Wall seconds of one `gfvla convert trials` and the jobs it submitted (0 for a local run)."""
    cmd = [GFVLA, "convert", "trials", str(bags), "--out", str(out), "--map", str(MAP), "--no-progress"]
    cmd += ["--workers", str(workers)]
    if slurm:
        cmd += ["--executor", "slurm", "--partition", slurm, "--cpus-per-task", "1", "--mem-per-cpu-gb", "2"]
        cmd += ["--job-name", "gfvla_bench", "--wait"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"bench_slurm: {' '.join(cmd)} failed: {r.stderr.strip().splitlines()[-1:]}")
    jobs = 0
    if slurm:
        tasks = int(re.search(r"\(job \d+, (\d+) task\(s\)\)", r.stderr).group(1))
        jobs = tasks + 3  # the array's tasks, the finishing job, two merge-stats jobs
    return dt, jobs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bags", type=int, default=32)
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--partition", default="cpu")
    args = ap.parse_args()
    started = False
    if not answers():  # none reachable: the one-node cluster on this machine, stopped again at the end
        r = subprocess.run(["bash", str(CLUSTER), "start"], capture_output=True, text=True)
        if r.returncode != 0:
            why = (r.stderr.strip().splitlines() or ["scripts/slurm_cluster.sh start failed"])[-1]
            raise SystemExit(f"bench_slurm: no SLURM cluster: {why}")
        os.environ["SLURM_CONF"] = r.stdout.strip().split("=", 1)[1]
        started = True
    try:
        return measure(args)
    finally:
        if started:
            subprocess.run(["bash", str(CLUSTER), "stop"], capture_output=True)


def answers() -> bool:
    if shutil.which("sinfo") is None:
        return False
    return subprocess.run(["sinfo", "-h"], capture_output=True).returncode == 0


def measure(args) -> int:
    nodes = subprocess.run(["sinfo", "-h", "-N", "-o", "%N %c %m"], capture_output=True, text=True).stdout
    print(f"cluster: partition {args.partition}; nodes (name, CPUs, MB): {nodes.strip()}")
    times: dict[tuple[int, str], list[float]] = {}
    jobs: dict[int, int] = {}
    with tempfile.TemporaryDirectory() as tmp:
        bags = make_bags(Path(tmp) / "bags", args.bags, args.seconds)
        for rep in range(args.repeats):
            for workers in (1, 3):
                for mode in ("local", "slurm"):
                    out = Path(tmp) / f"{mode}_{workers}_{rep}"
                    dt, n = convert(bags, out, workers, args.partition if mode == "slurm" else None)
                    times.setdefault((workers, mode), []).append(dt)
                    if n:
                        jobs[workers] = n
                    print(f"repeat {rep + 1}: {mode} --workers {workers}: {dt:.1f} s", flush=True)
                    shutil.rmtree(out)
                    for p in out.parent.glob(f"{out.name}.*"):
                        shutil.rmtree(p) if p.is_dir() else p.unlink()
    print(f"\n{args.bags} bags x {args.seconds:g} s, medians of {args.repeats}:")
    print("| workers | local s | slurm s | slurm / local | jobs | overhead per job s |")
    print("|---|---|---|---|---|---|")
    for workers in (1, 3):
        loc = statistics.median(times[(workers, "local")])
        slu = statistics.median(times[(workers, "slurm")])
        per_job = (slu - loc) / jobs[workers]
        print(f"| {workers} | {loc:.1f} | {slu:.1f} | {slu / loc:.2f} | {jobs[workers]} | {per_job:.1f} |")
        record(f"slurm over local, {workers} worker(s), {args.bags} bags", f"{slu / loc:.2f}x")
        record(f"slurm overhead per job, {workers} worker(s)", f"{per_job:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
