"""The convert pipeline as datatrove steps, and the executors that run them (what to do, separate from where).

* `ConvertChunks` (rank r of W converts chunks r, r+W, ... of the run plan: one dataset of many sources each,
  complete chunks skipped) and `FinishRun` (rank 0: the only chunk renamed, or several aggregated with
  `aggregate_datasets`; validation, report, rename).
* `run_local(plan, workers)`: in-process for one worker; otherwise datatrove's `LocalPipelineExecutor` with one
  task per worker (each worker process imports lerobot once and converts its chunks), and a progress bar counting
  finished sources.
* `slurm_executors(plan, ...)`: two `SlurmPipelineExecutor`s, the chunk array job (one task per chunk unless
  `tasks` says fewer) and the finishing job that depends on it; `.run()` on the second submits both.

Which work is done is decided by the chunk manifests in `<out>.partial/chunks/`, never by datatrove's completion
files (`skip_completed=False`): a rerun with another worker or task count maps ranks to chunks differently, and a
rank whose chunks are all complete returns at once. Each step counts what it did (`episodes`, `frames`,
`skipped`, `already_done`); datatrove prints the counts.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from datatrove.pipeline.base import PipelineStep

from gfvla_conversion.convert import RunPlan, SourceResult, convert_chunk, finish, sources_finished


class ConvertChunks(PipelineStep):
    """Convert this rank's chunks of the run plan in `<partial>`, one dataset of many sources each."""

    name = "gfvla convert chunks"
    type = "GFVLA"
    _requires_dependencies = ["lerobot", "av"]

    def __init__(self, partial: str | Path):
        super().__init__()
        self.partial = str(partial)

    def run(self, data: Any = None, rank: int = 0, world_size: int = 1):
        plan = RunPlan.load(self.partial)
        for c in range(rank, len(plan.chunks), world_size):
            with self.track_time():
                results = convert_chunk(plan, c)
            for r in results:
                self._count(r)
        return iter(())

    def _count(self, r: SourceResult) -> None:
        if r.status == "converted":
            self.stat_update("episodes", value=r.episodes)
            self.stat_update("frames", value=r.frames)
        elif r.status == "skipped":
            self.stat_update("skipped")
        else:
            self.stat_update("already_done")


class FinishRun(PipelineStep):
    """Rank 0: the final dataset from the complete chunks (renamed or aggregated), validated, moved into place."""

    name = "gfvla finish run"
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


def _preload_finish() -> None:
    try:
        import lerobot.datasets.aggregate  # noqa: F401 -- what finish() needs for several chunks

        import gfvla_conversion.validate  # noqa: F401
    except Exception as exc:  # noqa: BLE001 -- only a head start; finish() imports (and reports) it again
        import logging

        logging.getLogger(__name__).debug("preload failed: %s", exc)


def _quiet_datatrove() -> None:
    """datatrove logs every task start/end at INFO to stderr; keep warnings and errors (the task logs keep all)."""
    import sys

    from datatrove.utils.logging import logger

    logger.remove()
    logger.add(sys.stderr, level="WARNING")


def local_executor(plan: RunPlan, workers: int = 1):
    from datatrove.executor import LocalPipelineExecutor

    n = min(workers, max(1, len(plan.chunks)))
    return LocalPipelineExecutor(pipeline=[ConvertChunks(plan.partial)], tasks=n, workers=n,
                                 logging_dir=str(plan.partial / "logs"), skip_completed=False, start_method="spawn")


def run_local(plan: RunPlan, workers: int = 1, progress: bool = True) -> list[SourceResult]:
    """Convert every chunk of the plan on this machine. One worker runs `convert_chunk` in this process; more run
    `ConvertChunks` on datatrove's `LocalPipelineExecutor` (one task per worker) while this thread shows a
    progress bar counting finished sources."""
    probed = plan.probe_skipped()
    total = sum(1 for s in plan.sources if s.index not in probed)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=sources_finished(plan), desc="convert", unit="src", dynamic_ncols=True)
    try:
        if workers == 1 or len(plan.chunks) <= 1:
            results: list[SourceResult] = []

            def on_source(r: SourceResult) -> None:
                if bar is not None:
                    bar.update(1)
                    if r.status == "skipped":
                        bar.write(f"skipped {r.source}: {r.error}")

            for c in range(len(plan.chunks)):
                results += convert_chunk(plan, c, on_source=on_source)
            return results
        before = {c for c in range(len(plan.chunks)) if plan.manifest_file(c).is_file()}
        # This process only waits while the workers convert, then aggregates: import LeRobot's aggregation now,
        # in the background, so that its seconds of import (torch, datasets) are not serial after the workers.
        threading.Thread(target=_preload_finish, name="gfvla-preload", daemon=True).start()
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
                bar.n = sources_finished(plan)
                bar.refresh()
        if errors:
            raise errors[0]
        elapsed = time.perf_counter() - t0
    finally:
        if bar is not None:
            bar.close()
    from gfvla_conversion.convert import read_manifest

    results = []
    for c, idx in enumerate(plan.chunks):
        m = read_manifest(plan, c)
        if c in before or m is None:
            results += [SourceResult(i, plan.sources[i].path, "done" if m else "missing") for i in idx]
            continue
        results += [SourceResult(d["index"], d["source"], "converted", 1, d["frames"], elapsed)
                    for d in m["converted"]]
        results += [SourceResult(d["index"], d["source"], "skipped", error=d["error"]) for d in m["skipped"]]
    return results


def slurm_executors(plan: RunPlan, *, partition: str, time: str = "04:00:00", tasks: int | None = None,
                    workers: int = -1, cpus_per_task: int = 2, mem_per_cpu_gb: int = 4, qos: str = "normal",
                    job_name: str = "gfvla_convert", venv_path: str | None = None, env_command: str | None = None,
                    sbatch_args: dict | None = None, report: str | Path | None = None,
                    slurm_logs_folder: str | None = None):
    """(chunks executor, finishing executor): run `aggregate.run()` to submit both (the finishing job depends on
    the chunk array). `tasks` defaults to one array task per chunk (the plan's chunk count)."""
    from datatrove.executor import SlurmPipelineExecutor

    # Outside <out>.partial: the aggregation job removes that, and datatrove writes its completions and stats
    # after the step returns. `<out>.slurm/` keeps the sbatch scripts, task logs and slurm output.
    logs = Path(plan.out).with_name(Path(plan.out).name + ".slurm")
    n = min(tasks or len(plan.chunks), max(1, len(plan.chunks)))
    common = dict(partition=partition, qos=qos, venv_path=venv_path, env_command=env_command,
                  sbatch_args=sbatch_args or {})
    shards = SlurmPipelineExecutor(
        pipeline=[ConvertChunks(plan.partial)], tasks=n, workers=workers, time=time, cpus_per_task=cpus_per_task,
        skip_completed=False,
        mem_per_cpu_gb=mem_per_cpu_gb, job_name=job_name, logging_dir=str(logs / "shards"),
        slurm_logs_folder=slurm_logs_folder or str(logs / "slurm" / "shards"), **common)
    aggregate = SlurmPipelineExecutor(
        pipeline=[FinishRun(plan.partial, report)], tasks=1, workers=1, time=time,
        cpus_per_task=cpus_per_task, mem_per_cpu_gb=mem_per_cpu_gb, job_name=f"{job_name}_aggregate",
        logging_dir=str(logs / "aggregate"), slurm_logs_folder=slurm_logs_folder or str(logs / "slurm" / "aggregate"),
        depends=shards, **common)
    return shards, aggregate
