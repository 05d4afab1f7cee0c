"""The slurm jobs of a conversion: submitted through datatrove, watched through `squeue`, a failure told in one line.

* `TrackedSlurmExecutor`: datatrove's `SlurmPipelineExecutor` that also keeps the id of the merge-stats job it
  submits (datatrove drops it), so that a waiting submitter waits for every job of the run.
* `write_rank_failure` (in the failing array task) and `rank_failure` (in the submitter): why a shard failed, one
  line in `<out>.partial/failures/rank_<r>.json`.
* `wait_for(jobs, spec)`: poll `squeue` until none of the run's jobs is pending or running (a progress bar counts
  finished sources meanwhile), then the outcome: done, or the first failed shard, its state and why.

Job states come from `squeue --states=all`, which lists a finished job for `MinJobAge` (slurm.conf, 300 s by
default); no accounting database (`sacct`) is needed.
"""

from __future__ import annotations

import json
import re
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from datatrove.executor import slurm as datatrove_slurm
from datatrove.executor.slurm import SlurmPipelineExecutor

from gfvla_conversion.common.errors import one_line
from gfvla_conversion.run.run_spec import RunSpec
from gfvla_data.errors import GfvlaError

ACTIVE = {"PENDING", "CONFIGURING", "RUNNING", "COMPLETING", "SUSPENDED", "REQUEUED", "RESIZING", "STAGE_OUT"}


class TrackedSlurmExecutor(SlurmPipelineExecutor):
    """A `SlurmPipelineExecutor` that keeps `merge_stats_job_id` (the job datatrove adds after each executor's
    array to merge its stats)."""

    merge_stats_job_id: str | None = None

    def launch_merge_stats(self):
        self.merge_stats_job_id = datatrove_slurm.launch_slurm_job(
            self.get_launch_file_contents(
                {
                    **self.get_sbatch_args(),
                    "cpus-per-task": 1,
                    "mem-per-cpu": "1G",
                    "dependency": f"afterok:{self.job_id}",
                },
                f"merge_stats {self.logging_dir.resolve_paths('stats')} "
                f"-o {self.logging_dir.resolve_paths('stats.json')}",
            ),
            self.job_id_retriever,
        )


def _failures(spec: RunSpec) -> Path:
    return spec.partial / "failures"


def clear_rank_failures(spec: RunSpec) -> None:
    """Before a (re)submission: the failures of an earlier attempt are not this one's."""
    d = _failures(spec)
    if d.is_dir():
        for f in d.glob("rank_*.json"):
            f.unlink(missing_ok=True)


def write_rank_failure(spec: RunSpec, rank: int, chunks, exc: BaseException) -> None:
    """In a shard's task: why rank `rank` failed, for the submitter (which falls back on the task's slurm
    output where this file could not be written)."""
    d = _failures(spec)
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f".rank_{rank}.json.tmp"
    tmp.write_text(json.dumps({"rank": rank, "chunks": list(chunks), "error": one_line(exc)}))
    tmp.replace(d / f"rank_{rank}.json")


def rank_failure(spec: RunSpec, rank: int) -> str | None:
    try:
        return json.loads((_failures(spec) / f"rank_{rank}.json").read_text())["error"]
    except (OSError, ValueError, KeyError):
        return None


@dataclass(frozen=True)
class SubmittedRun:
    """The jobs of one submission: the shard array, the finishing job, and their merge-stats jobs."""

    shards: str
    shard_tasks: int
    finish: str
    others: tuple[str, ...]
    shard_logs: Path  # datatrove's slurm_logs_folder of the shards: <array id>_<task>.out
    finish_logs: Path

    @property
    def ids(self) -> tuple[str, ...]:
        return (self.shards, self.finish, *self.others)


@dataclass(frozen=True)
class JobState:
    job: str  # "12" or, for an array task, "12_3"
    state: str  # squeue's %T: PENDING, RUNNING, COMPLETED, FAILED, CANCELLED, TIMEOUT, OUT_OF_MEMORY, ...
    reason: str


def squeue(ids: tuple[str, ...]) -> list[JobState]:
    """Every job and array task of `ids` that slurm still knows, finished ones included."""
    out: list[JobState] = []
    for i in ids:  # one at a time: squeue refuses the whole list when one id is no longer known
        r = subprocess.run(
            ["squeue", "--noheader", "--array", "--states=all", f"--jobs={i}", "--format=%i|%T|%r"],
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            continue
        for line in r.stdout.splitlines():
            if line.count("|") == 2:
                job, state, reason = line.strip().split("|")
                out.append(JobState(job, state, reason))
    return out


def cancel(ids: tuple[str, ...]) -> None:
    """scancel what was submitted (a submission that failed half-way leaves nothing queued)."""
    if ids:
        subprocess.run(["scancel", *ids], capture_output=True)


_EXCEPTION_LINE = re.compile(r"^[A-Za-z_][\w.]*(Error|Exception|Failure|Unavailable)\b: ")
_SRUN_LABEL = re.compile(r"^\d+: ")  # srun -l puts the task number before each line


def _why_from_log(log: Path) -> str | None:
    """The exception line of a task's slurm output (the last one that names an exception), else its last line
    that is not srun's own."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return None
    lines = [_SRUN_LABEL.sub("", ln).strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith(("srun: ", "+ "))]
    exc = [ln for ln in lines if _EXCEPTION_LINE.match(ln)]
    if exc:
        return exc[-1].split(": ", 1)[1]
    return lines[-1] if lines else None


@dataclass(frozen=True)
class Outcome:
    ok: bool
    message: str  # one line: why it failed and what to do ("" when ok)


def outcome(jobs: SubmittedRun, spec: RunSpec, states: list[JobState]) -> Outcome:
    """The run's verdict once none of its jobs is active."""
    by_job = {s.job: s for s in states}
    resume = "fix it and rerun the same command with --resume (complete chunks are kept)"
    for rank in range(jobs.shard_tasks):
        task = f"{jobs.shards}_{rank}"
        s = by_job.get(task) or (by_job.get(jobs.shards) if jobs.shard_tasks == 1 else None)
        if s is None or s.state == "COMPLETED":
            continue
        log = jobs.shard_logs / f"{jobs.shards}_{rank}.out"
        if s.state == "CANCELLED":
            why = "cancelled" + (f" ({s.reason})" if s.reason not in ("None", "") else "")
            return Outcome(
                False,
                f"{spec.out}: shard {rank} of {jobs.shard_tasks} (slurm job {task}) was {why}; rerun the same "
                "command with --resume (complete chunks are kept)",
            )
        why = rank_failure(spec, rank) or _why_from_log(log) or "no message"
        return Outcome(
            False,
            f"{spec.out}: shard {rank} of {jobs.shard_tasks} (slurm job {task}) {s.state}: {why}; {resume} "
            f"(log: {log})",
        )
    if Path(spec.out).is_dir() and not spec.partial.exists():
        return Outcome(True, "")
    f = by_job.get(f"{jobs.finish}_0") or by_job.get(jobs.finish)
    log = jobs.finish_logs / f"{jobs.finish}_0.out"
    state = f.state if f else "ended"
    why = _why_from_log(log) or "no message"
    return Outcome(
        False,
        f"{spec.out}: the finishing job (slurm job {jobs.finish}) {state}: {why}; {resume} (log: {log})",
    )


def wait_for(jobs: SubmittedRun, spec: RunSpec, progress: bool = True, poll_s: float = 1.0) -> Outcome:
    """Block until no job of the run is pending or running; its outcome. A bar counts finished sources."""
    from gfvla_conversion.run.chunk_manifest import sources_finished

    bar = None
    if progress:
        from tqdm import tqdm

        probed = spec.probe_skipped()
        total = sum(1 for s in spec.sources if s.index not in probed)
        bar = tqdm(total=total, desc="convert (slurm)", unit="src", dynamic_ncols=True)
    try:
        while True:
            states = squeue(jobs.ids)
            if bar is not None and spec.partial.exists():
                bar.n = sources_finished(spec)
                bar.refresh()
            if not any(s.state in ACTIVE for s in states):
                break
            time.sleep(poll_s)
    finally:
        if bar is not None:
            bar.close()
    return outcome(jobs, spec, states)


def submission_failure(exc: BaseException, partition: str) -> GfvlaError:
    """sbatch missing or refusing a job: one line with the fix (sbatch's own message is printed above it)."""
    if isinstance(exc, FileNotFoundError):
        return GfvlaError(
            "--executor slurm: sbatch not found; run on a SLURM login node, or start the one-node cluster "
            "(bash scripts/slurm_cluster.sh start) and export the SLURM_CONF it prints"
        )
    if isinstance(exc, subprocess.CalledProcessError):
        return GfvlaError(
            f"--executor slurm: sbatch refused the job (exit {exc.returncode}, its message is above); check "
            f"--partition {partition} (sinfo lists them), --cpus-per-task and --mem-per-cpu-gb"
        )
    return GfvlaError(f"--executor slurm: submission failed: {one_line(exc)}")
