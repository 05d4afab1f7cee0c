"""The convert pipeline as datatrove steps, and the executors that run them (what to do, separate from where).

* `ConvertShards` (rank r of W converts sources r, r+W, ...: one shard dataset per source, skipping complete
  shards) and `AggregateShards` (rank 0: `aggregate_datasets` of the shards into the final dataset, rename).
* `run_local(plan, workers)`: `LocalPipelineExecutor`, one task per source, `workers` at a time (in-process for
  one worker), with a progress bar counting finished shards.
* `slurm_executors(plan, ...)`: two `SlurmPipelineExecutor`s, the shard array job and the aggregation job that
  depends on it; `.run()` on the second submits both (completed ranks are skipped on a rerun, through datatrove's
  completions in `<out>.slurm/` and the complete shards themselves).

Each step counts what it did (`episodes`, `frames`, `skipped`, `already_done`); datatrove prints the counts.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from datatrove.pipeline.base import PipelineStep

from gfvla_conversion.convert import RunPlan, ShardResult, convert_one, finish, shard_state


class ConvertShards(PipelineStep):
    """Convert this rank's sources of the run plan in `<partial>`, one shard dataset each."""

    name = "gfvla convert shards"
    type = "GFVLA"
    _requires_dependencies = ["lerobot", "av"]

    def __init__(self, partial: str | Path):
        super().__init__()
        self.partial = str(partial)

    def run(self, data: Any = None, rank: int = 0, world_size: int = 1):
        plan = RunPlan.load(self.partial)
        for s in plan.sources[rank::world_size]:
            if any(d["index"] == s.index for d in plan.probe_skips):
                continue
            with self.track_time():
                r = convert_one(plan, s)
            self._count(r)
        return iter(())

    def _count(self, r: ShardResult) -> None:
        if r.status == "converted":
            self.stat_update("episodes", value=r.episodes)
            self.stat_update("frames", value=r.frames)
        elif r.status == "skipped":
            self.stat_update("skipped")
        else:
            self.stat_update("already_done")


class AggregateShards(PipelineStep):
    """Rank 0: aggregate the complete shards in source order into the final dataset and move it into place."""

    name = "gfvla aggregate shards"
    type = "GFVLA"
    _requires_dependencies = ["lerobot"]

    def __init__(self, partial: str | Path, report: str | Path | None = None):
        super().__init__()
        self.partial = str(partial)
        self.report = str(report) if report else None

    def run(self, data: Any = None, rank: int = 0, world_size: int = 1):
        if rank == 0:
            plan = RunPlan.load(self.partial)
            rep = finish(plan, Path(self.report) if self.report else None)
            self.stat_update("episodes", value=rep["episodes"])
            self.stat_update("frames", value=rep["frames"])
            self.stat_update("skipped", value=len(rep["skipped"]))
        return iter(())


def _quiet_datatrove() -> None:
    """datatrove logs every task start/end at INFO to stderr; keep warnings and errors (the task logs keep all)."""
    import sys

    from datatrove.utils.logging import logger

    logger.remove()
    logger.add(sys.stderr, level="WARNING")


def local_executor(plan: RunPlan, workers: int = 1):
    from datatrove.executor import LocalPipelineExecutor

    return LocalPipelineExecutor(pipeline=[ConvertShards(plan.partial)], tasks=len(plan.sources),
                                 workers=min(workers, max(1, len(plan.sources))),
                                 logging_dir=str(plan.partial / "logs"), start_method="spawn")


def run_local(plan: RunPlan, workers: int = 1, progress: bool = True) -> list[ShardResult]:
    """Convert every source of the plan on this machine. One worker runs `convert_one` in this process (exact
    progress, no datatrove task logs); more run `ConvertShards` on datatrove's `LocalPipelineExecutor`, one task
    per source, while this thread shows a progress bar counting finished shards."""
    todo = [s for s in plan.sources if not any(d["index"] == s.index for d in plan.probe_skips)]
    before = {s.index: shard_state(plan, s) for s in todo}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), initial=sum(v is not None for v in before.values()), desc="convert",
                   unit="src", dynamic_ncols=True)
    try:
        if workers == 1:
            results = []
            for s in todo:
                r = convert_one(plan, s)
                results.append(r)
                if bar is not None and r.status != "done":
                    bar.update(1)
                    if r.status == "skipped":
                        bar.write(f"skipped {s.path}: {r.error}")
            return results
        executor = local_executor(plan, workers)
        _quiet_datatrove()
        errors: list[BaseException] = []

        def target() -> None:
            try:
                executor.run()
            except BaseException as exc:  # noqa: BLE001 -- re-raised in the caller's thread
                errors.append(exc)

        t0 = time.perf_counter()
        th = threading.Thread(target=target, daemon=True)
        th.start()
        while th.is_alive():
            th.join(0.5)
            if bar is not None:
                bar.n = sum(shard_state(plan, s) is not None for s in todo)
                bar.refresh()
        if errors:
            raise errors[0]
        elapsed = time.perf_counter() - t0
    finally:
        if bar is not None:
            bar.close()
    results = []
    for s in todo:
        state = shard_state(plan, s)
        status = "done" if before[s.index] is not None else (state or "missing")
        results.append(ShardResult(s.index, s.path, status, seconds=elapsed))
    return results


def slurm_executors(plan: RunPlan, *, partition: str, time: str = "04:00:00", tasks: int | None = None,
                    workers: int = -1, cpus_per_task: int = 2, mem_per_cpu_gb: int = 4, qos: str = "normal",
                    job_name: str = "gfvla_convert", venv_path: str | None = None, env_command: str | None = None,
                    sbatch_args: dict | None = None, report: str | Path | None = None,
                    slurm_logs_folder: str | None = None):
    """(shards executor, aggregate executor): run `aggregate.run()` to submit both (the aggregation depends on the
    shard array). `tasks` defaults to one array task per source."""
    from datatrove.executor import SlurmPipelineExecutor

    # Outside <out>.partial: the aggregation job removes that, and datatrove writes its completions and stats
    # after the step returns. `<out>.slurm/` keeps the sbatch scripts, task logs and slurm output.
    logs = Path(plan.out).with_name(Path(plan.out).name + ".slurm")
    n = tasks or len(plan.sources)
    common = dict(partition=partition, qos=qos, venv_path=venv_path, env_command=env_command,
                  sbatch_args=sbatch_args or {})
    shards = SlurmPipelineExecutor(
        pipeline=[ConvertShards(plan.partial)], tasks=n, workers=workers, time=time, cpus_per_task=cpus_per_task,
        mem_per_cpu_gb=mem_per_cpu_gb, job_name=job_name, logging_dir=str(logs / "shards"),
        slurm_logs_folder=slurm_logs_folder or str(logs / "slurm" / "shards"), **common)
    aggregate = SlurmPipelineExecutor(
        pipeline=[AggregateShards(plan.partial, report)], tasks=1, workers=1, time=time,
        cpus_per_task=cpus_per_task, mem_per_cpu_gb=mem_per_cpu_gb, job_name=f"{job_name}_aggregate",
        logging_dir=str(logs / "aggregate"), slurm_logs_folder=slurm_logs_folder or str(logs / "slurm" / "aggregate"),
        depends=shards, **common)
    return shards, aggregate
