"""`gfvla convert --executor slurm` on a real one-node SLURM cluster (scripts/slurm_cluster.sh; see
fixtures/slurm.py for when these tests skip): three tiny trials without cameras, one array task per chunk.

* the result equals `--executor local` with the same workers (episodes, frames, every parquet row, stats);
* a rank cancelled with scancel while it runs: nothing is left queued (the finishing job's dependency can no
  longer be met), and the same command with --resume reconverts only that rank's chunk and ends with the same
  dataset;
* a shard whose input fails inside the conversion (not in the pre-scan): one line naming the shard, its slurm
  job, the source and why; exit 2; nothing left queued."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from fixtures.slurm import cluster_partition, queued, wait_until  # noqa: F401 (the fixture slurm_partition)
from fixtures.sources import episode_set, make_bags

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]  # a 1-CPU node runs every job in turn
ROOT = Path(__file__).resolve().parents[2]
MAP = ROOT / "recipes" / "gfvla_sim_trials_no_cameras.yaml"
GFVLA = str(Path(sys.executable).with_name("gfvla"))
# one CPU per task: on a 2-CPU node two of the three tasks run at once, the third waits for a free CPU
SLURM = [
    "--executor",
    "slurm",
    "--workers",
    "3",
    "--cpus-per-task",
    "1",
    "--mem-per-cpu-gb",
    "2",
    "--time",
    "00:10:00",
]


def gfvla(*argv, check: bool = True, timeout: float = 800) -> subprocess.CompletedProcess:
    # --wait may wait behind other tests' jobs (the training test's) on a small node
    r = subprocess.run([GFVLA, *map(str, argv)], capture_output=True, text=True, timeout=timeout)
    if check:
        assert r.returncode == 0, r.stderr[-3000:]
    return r


def convert_args(bags: Path, out: Path, *extra) -> list:
    return [
        "convert",
        "trials",
        bags,
        "--out",
        out,
        "--map",
        MAP,
        "--repo-id",
        "local/t",
        "--no-progress",
        *extra,
    ]


def _nan_at_20(k, t, msg):
    if k == 20:
        msg["pose"]["position"]["x"] = math.nan
    return t, msg


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> Path:
    """t0..t2 of different lengths (the episode set tells them apart)."""
    from fixtures.bagmaker import write_trial

    d = tmp_path_factory.mktemp("slurm_bags")
    for i in range(3):
        write_trial(d / f"t{i}.mcap", duration=0.8 + 0.2 * i)
    return d


@pytest.fixture(scope="module")
def local(bags, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("slurm_local") / "ds"
    gfvla(*convert_args(bags, out, "--workers", "3"))
    return out


def contents(root: Path) -> dict:
    """What two conversions must agree on: the episode set, info's counts, every data row, the stats."""
    info = json.loads((root / "meta" / "info.json").read_text())
    data = pa.concat_tables([pq.read_table(f) for f in sorted((root / "data").rglob("*.parquet"))])
    return {
        "episodes": episode_set(root),
        "counts": (info["total_episodes"], info["total_frames"]),
        "data": data.sort_by("index").to_pylist(),
        "stats": json.loads((root / "meta" / "stats.json").read_text()),
    }


def job_of(stderr: str, name: str) -> str:
    return re.search(rf"submitted {name} \(job (\d+),", stderr).group(1)


def test_slurm_equals_local(slurm_partition, bags, local, tmp_path):
    out = tmp_path / "ds"
    r = gfvla(
        *convert_args(bags, out, *SLURM, "--partition", slurm_partition, "--job-name", "gfvla_t_eq", "--wait")
    )
    assert "episodes" in r.stdout and not out.with_name("ds.partial").exists()
    want, got = contents(local), contents(out)
    assert got["counts"] == want["counts"] == (3, want["counts"][1]) and want["counts"][1] > 0
    assert got == want
    assert queued("gfvla_t_eq") == []


def _task_states(job: str) -> dict[int, str]:
    r = subprocess.run(
        ["squeue", "--noheader", "--array", f"--jobs={job}", "--format=%i|%T"], capture_output=True, text=True
    )
    states = {}
    for line in r.stdout.splitlines():
        task, state = line.strip().split("|")
        if re.fullmatch(rf"{job}_\d+", task):
            states[int(task.split("_")[1])] = state
    return states


def _counts(stats_file: Path) -> dict[str, int]:
    """A rank's counts (`ConvertChunks.stat_update`) in datatrove's stats file of the rerun."""
    [step] = json.loads(stats_file.read_text())
    return {k: v["total"] if isinstance(v, dict) else v for k, v in step["stats"].items()}


def test_scancel_a_running_rank_then_resume(slurm_partition, bags, local, tmp_path):
    out = tmp_path / "ds"
    chunks = tmp_path / "ds.partial" / "chunks"
    args = convert_args(bags, out, *SLURM, "--partition", slurm_partition, "--job-name", "gfvla_t_kill")
    job = job_of(gfvla(*args).stderr, "gfvla_t_kill")

    def running_rank_with_a_chunk_done():  # rank r converts chunk r (one chunk per array task)
        done = {c for c in range(3) if (chunks / f"c{c:05d}.json").is_file()}
        running = [r for r, s in _task_states(job).items() if s == "RUNNING" and r not in done]
        return (done, running[0]) if done and running else None

    done, victim = wait_until(running_rank_with_a_chunk_done, 240, "a chunk complete while another rank runs")
    subprocess.run(["scancel", f"{job}_{victim}"], check=True)
    wait_until(lambda: not queued("gfvla_t_kill"), 60, "the run's jobs gone after scancel")
    assert not out.exists()
    kept = {c: (chunks / f"c{c:05d}.json").stat().st_mtime_ns for c in done}

    r = gfvla(*args, "--resume", "--wait")
    assert "episodes" in r.stdout
    assert contents(out) == contents(local)
    stats = out.with_name("ds.slurm") / "shards" / "stats"
    for c in kept:  # the complete chunks were not converted again
        counts = _counts(stats / f"{c:05d}.json")
        assert counts.get("already_done") == 1 and "episodes" not in counts, counts
    assert _counts(stats / f"{victim:05d}.json").get("episodes") == 1
    assert queued("gfvla_t_kill") == []


def test_a_failing_shard_is_named_in_one_line(slurm_partition, tmp_path):
    """t1 has a NaN pose, which the pre-scan does not read: rank 1's conversion fails (--on-error fail)."""
    from fixtures.bagmaker import edit, write_trial

    bags = make_bags(tmp_path / "bags", n=3, duration=0.8)
    write_trial(bags / "t1.mcap", duration=0.8, mutate=edit("/left_arm/ee_pose", _nan_at_20))
    out = tmp_path / "f"
    r = gfvla(
        *convert_args(bags, out, *SLURM, "--partition", slurm_partition, "--job-name", "gfvla_t_fail"),
        "--on-error",
        "fail",
        "--wait",
        check=False,
    )
    assert r.returncode == 2, r.stderr[-2000:]
    [line] = [ln for ln in r.stderr.splitlines() if "error:" in ln]
    assert re.search(r"shard 1 of 3 \(slurm job \d+_1\) FAILED: \S*t1\.mcap: .*NaN.*--resume", line), line
    assert not out.exists()
    assert queued("gfvla_t_fail") == []
