"""The convert pipeline as datatrove steps, and the executors that run them (what to do, separate from where).

* `ConvertChunks` (rank r of W converts chunks r, r+W, ... of the run spec: one dataset of many sources each,
  complete chunks skipped) and `FinishRun` (rank 0: the only chunk renamed, or several aggregated with
  `aggregate_datasets`; validation, report, rename).
* `run_local(spec, workers)`: rank 0 in this process; for more workers, ranks 1.. in one child process that runs
  them on datatrove's `LocalPipelineExecutor` (in the child itself for 2 workers, on a pool of spawned processes
  for more), started before this process imports LeRobot; a progress bar counts finished sources. Every converting
  process pays LeRobot's import once; the parent needs it to finish anyway, so it converts too. The child leads a
  process group that dies with the parent (PR_SET_PDEATHSIG), so a SIGKILLed run leaves nobody writing; its stderr
  goes to `<out>.partial/logs/ranks.stderr.log` (errors reach the parent through a pipe).
* `slurm_executors(spec, ...)`: two `SlurmPipelineExecutor`s, the chunk array job (one task per chunk unless
  `tasks` says fewer) and the finishing job that depends on it; `.run()` on the second submits both.

Which work is done is decided by the chunk manifests in `<out>.partial/chunks/`, never by datatrove's
completion files (`skip_completed=False`): a rerun with another worker or task count maps ranks to chunks
differently, and a rank whose chunks are all complete returns at once. Each step counts what it did
(`episodes`, `frames`, `skipped`, `already_done`); datatrove prints the counts.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any

from datatrove.pipeline.base import PipelineStep

from gfvla_conversion import lerobot_changes
from gfvla_conversion.common.environment_errors import EnvironmentFailure
from gfvla_conversion.run.chunk_manifest import SourceResult, run_results, sources_finished
from gfvla_conversion.run.convert_chunk import convert_chunk, rank_chunks
from gfvla_conversion.run.finish import finish
from gfvla_conversion.run.run_spec import RunSpec
from gfvla_conversion.write.background_import import conversion_only_process, start_writer_imports


def _changes(spec: RunSpec) -> tuple[str, ...]:
    from gfvla_conversion.write.encoding import EncodingOptions

    return lerobot_changes.for_encoding(EncodingOptions.from_dict(spec.encoding).streaming)


class ConvertChunks(PipelineStep):
    """Convert this rank's chunks of the run spec in `<partial>`, one dataset of many sources each."""

    name = "gfvla convert chunks"
    type = "GFVLA"
    _requires_dependencies = ["lerobot", "av"]

    def __init__(self, partial: str | Path, die_with_parent: bool = False):
        super().__init__()
        self.partial = str(partial)
        self.die_with_parent = die_with_parent  # local pool workers: SIGKILLed when their parent is

    def run(self, data: Any = None, rank: int = 0, world_size: int = 1):
        if self.die_with_parent:  # a local pool worker: a process of its own, for this conversion only
            _die_with_parent()
            conversion_only_process()
        start_writer_imports()  # while the first source is read
        spec = RunSpec.load(self.partial)
        chunks = rank_chunks(spec, rank, world_size)
        try:
            # a worker's part of the run: LeRobot's parts replaced as convert() has them
            with lerobot_changes.installed(_changes(spec), now=False):
                for c in chunks:
                    with self.track_time():
                        results = convert_chunk(spec, c)
                    for r in results:
                        self._count(r)
        except Exception as exc:
            # a slurm task: `gfvla convert --wait` reads why it failed
            if "SLURM_ARRAY_TASK_ID" in os.environ:
                from gfvla_conversion.run.slurm_jobs import write_rank_failure

                write_rank_failure(spec, rank, chunks, exc)
            raise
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
            spec = RunSpec.load(self.partial)
            with lerobot_changes.installed(_changes(spec), now=False):
                rep = finish(spec, Path(self.report) if self.report else None)
            self.stat_update("episodes", value=rep["episodes"])
            self.stat_update("frames", value=rep["frames"])
            self.stat_update("skipped", value=len(rep["skipped"]))
        return iter(())


def quiet_datatrove() -> None:
    """datatrove logs every task start/end at INFO to stderr; keep warnings and errors (the task logs keep all)."""
    import sys

    from datatrove.utils.logging import logger

    logger.remove()
    logger.add(sys.stderr, level="WARNING")


def _die_with_parent(sig: int | None = None) -> None:
    """Linux: have the kernel send `sig` (default SIGKILL) to this process when the process that started it
    dies (a SIGKILLed `gfvla convert` must not leave workers writing into `<out>.partial` while the user
    reruns it with --resume). Not inherited by processes this one starts."""
    import ctypes
    import signal
    import sys

    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL if sig is None else sig)
        import multiprocessing as mp
        import os

        parent = mp.parent_process()
        if parent is not None and not parent.is_alive():  # it died before prctl took effect
            os._exit(1)


def _lead_own_group() -> None:
    """The ranks child: lead a process group of its own (datatrove's manager and pool processes join it) and
    kill that whole group when the parent dies (SIGTERM through PR_SET_PDEATHSIG, which alone would only reach
    this process) or when the parent kills it (`OtherRanks.kill`)."""
    import os
    import signal

    os.setpgid(0, 0)
    signal.signal(signal.SIGTERM, lambda *_: os.killpg(os.getpgrp(), signal.SIGKILL))
    _die_with_parent(signal.SIGTERM)


def other_ranks_executor(partial: str | Path, world: int):
    """Ranks 1..world-1 of a `world`-rank local run on datatrove's LocalPipelineExecutor (run in-process when
    that is one rank, else a pool of spawned workers). Rank 0 is the calling `gfvla convert` process's own."""
    from datatrove.executor import LocalPipelineExecutor

    return LocalPipelineExecutor(
        pipeline=[ConvertChunks(partial, die_with_parent=world > 2)],
        tasks=world,
        workers=world - 1,
        local_tasks=world - 1,
        local_rank_offset=1,
        logging_dir=str(Path(partial) / "logs"),
        skip_completed=False,
        start_method="spawn",
    )


STDERR_LOG = "ranks.stderr.log"  # in <out>.partial/logs: what the ranks child and its pool write to stderr


def _stderr_to(path: Path) -> None:
    """Point this process's stderr (fd 2, inherited by what it starts) at `path`: datatrove's per-task INFO
    lines and LeRobot's warnings from the other ranks would otherwise break the parent's progress bar. Errors
    still reach the user: the child hands its exception to the parent."""
    import os
    import sys

    path.parent.mkdir(parents=True, exist_ok=True)
    sys.stderr.flush()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 2)
    os.close(fd)


def _run_other_ranks(partial: str, world: int, conn) -> None:
    """Child process: ranks 1..world-1; sends None when done, else the error (as a GfvlaError when it is not
    picklable) and exits 1."""
    _lead_own_group()
    conversion_only_process()
    _stderr_to(Path(partial) / "logs" / STDERR_LOG)
    quiet_datatrove()
    try:
        other_ranks_executor(partial, world).run()
    except BaseException as exc:  # noqa: BLE001 -- handed to the parent, which raises it
        import pickle

        from gfvla_data.errors import GfvlaError

        try:
            pickle.dumps(exc)
        except Exception:  # noqa: BLE001
            exc = GfvlaError(f"{type(exc).__name__}: {exc}")
        conn.send(exc)
        conn.close()
        raise SystemExit(1) from None
    conn.send(None)
    conn.close()


class OtherRanks:
    """Ranks 1..world-1 in one spawned child process (`_run_other_ranks`), started before this process imports
    LeRobot so that both imports run at once; the child and everything it starts die with this process."""

    def __init__(self, spec: RunSpec, world: int):
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self.partial = spec.partial
        self._recv, send = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(
            target=_run_other_ranks,
            args=(str(spec.partial), world, send),
            name="gfvla-convert-ranks",
            daemon=False,
        )
        self.proc.start()
        send.close()
        self.error: BaseException | None = None
        self._done = False
        self._lock = threading.Lock()  # the progress thread and the main thread both poll

    def poll(self) -> bool:
        """True once the child has reported (or died without reporting); sets `error`."""
        with self._lock:
            return self._poll()

    def _poll(self) -> bool:
        if self._done:
            return True
        try:
            if self._recv.poll():
                self.error = self._recv.recv()
                self._done = True
        except (EOFError, OSError):
            self._done = True
        if not self._done and not self.proc.is_alive():
            self.proc.join()
            self._done = True
        if self._done and self.error is None and self.proc.exitcode not in (0, None):
            from gfvla_data.errors import GfvlaError

            self.error = GfvlaError(
                f"a conversion worker died (exit code {self.proc.exitcode}); see "
                f"{self.partial}/logs/{STDERR_LOG} and rerun with --resume"
            )
        return self._done

    def wait(self) -> BaseException | None:
        """Block until the child reports (its ranks are done) or dies; its error, if any. Not joined here: its
        interpreter's teardown (about a second with torch loaded) overlaps this process's aggregation, and
        multiprocessing joins it at exit."""
        while not self.poll():
            time.sleep(0.05)
        return self.error

    def kill(self) -> None:
        """SIGKILL the child's process group (it, datatrove's manager and pool); the child alone if it has not
        yet made its group."""
        import os
        import signal

        if self.proc.is_alive():
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                self.proc.kill()
        self.proc.join()


def run_local(spec: RunSpec, workers: int = 1, progress: bool = True) -> list[SourceResult]:
    """Convert every chunk of the spec on this machine: rank 0 of `workers` in this process (one worker: all
    chunks) and, for more, ranks 1.. in a child process on datatrove's `LocalPipelineExecutor`, while a thread
    shows a progress bar counting finished sources.

    Why rank 0 runs here rather than on a pool of `workers` processes: every process that converts pays
    LeRobot's import (torch, torchvision, HF datasets: ~4 s of CPU); this process needs it anyway to finish
    (aggregate, validate), so a pool would pay it once more, on the same cores, for nothing. The child is
    started first so that its import and this process's run side by side."""
    import _thread

    n = min(workers, max(1, len(spec.chunks)))
    probed = spec.probe_skipped()
    total = sum(1 for s in spec.sources if s.index not in probed)
    before = {c for c in range(len(spec.chunks)) if spec.manifest_file(c).is_file()}
    others = OtherRanks(spec, n) if n > 1 else None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=total, initial=sources_finished(spec), desc="convert", unit="src", dynamic_ncols=True
        )
    stop = threading.Event()
    failed: list[BaseException] = []
    # the progress thread interrupts this thread's conversion (KeyboardInterrupt) only while it is converting
    converting, converting_lock = [True], threading.Lock()

    def watch() -> None:
        """Progress from the chunks' progress files; stop this process's rank when the child fails."""
        while not stop.wait(0.5):
            if bar is not None:
                bar.n = sources_finished(spec)
                bar.refresh()
            if (
                others is not None
                and others.poll()
                and others.error is not None
                and (spec.on_error == "fail" or isinstance(others.error, EnvironmentFailure))
            ):
                with converting_lock:
                    if converting[0]:
                        failed.append(others.error)
                        _thread.interrupt_main()
                return

    def on_source(r: SourceResult) -> None:
        if bar is not None and r.status == "skipped":
            bar.write(f"skipped {r.source}: {r.error}")

    watcher = threading.Thread(target=watch, name="gfvla-progress", daemon=True)
    if bar is not None or others is not None:  # nothing to watch otherwise
        watcher.start()
    t0 = time.perf_counter()
    try:
        for c in rank_chunks(spec, 0, n):
            convert_chunk(spec, c, on_source=on_source)
        with converting_lock:
            converting[0] = False
        if others is not None and (err := others.wait()) is not None:
            raise err
    except KeyboardInterrupt:
        if others is not None:
            others.kill()
        if failed:
            raise failed[0] from None
        raise
    except BaseException:
        if others is not None:
            others.kill()
        raise
    finally:
        stop.set()
        if watcher.is_alive():
            watcher.join()
        if bar is not None:
            bar.n = sources_finished(spec)
            bar.close()
    elapsed = time.perf_counter() - t0
    return run_results(spec, before, elapsed)


def slurm_executors(
    spec: RunSpec,
    *,
    partition: str,
    time: str = "04:00:00",
    tasks: int | None = None,
    workers: int = -1,
    cpus_per_task: int = 2,
    mem_per_cpu_gb: int = 4,
    qos: str = "normal",
    job_name: str = "gfvla_convert",
    venv_path: str | None = None,
    env_command: str | None = None,
    sbatch_args: dict | None = None,
    report: str | Path | None = None,
    slurm_logs_folder: str | None = None,
):
    """(chunks executor, finishing executor): run `aggregate.run()` to submit both (the finishing job depends
    on the chunk array). `tasks` defaults to one array task per chunk (the spec's chunk count)."""
    from gfvla_conversion.run.slurm_jobs import TrackedSlurmExecutor, clear_rank_failures

    clear_rank_failures(spec)
    # Outside <out>.partial: the aggregation job removes that, and datatrove writes its completions and stats
    # after the step returns. `<out>.slurm/` keeps the sbatch scripts, task logs and slurm output.
    logs = Path(spec.out).with_name(Path(spec.out).name + ".slurm")
    n = min(tasks or len(spec.chunks), max(1, len(spec.chunks)))
    common = dict(
        partition=partition,
        qos=qos,
        venv_path=venv_path,
        # without --venv-path the jobs run the Python (and datatrove's launch_pickled_pipeline) of this process
        env_command=env_command or (None if venv_path else _path_command()),
        # a job whose dependency failed or was cancelled is cancelled too, never left pending for ever
        sbatch_args={"kill-on-invalid-dep": "yes", **(sbatch_args or {})},
    )
    shards = TrackedSlurmExecutor(
        pipeline=[ConvertChunks(spec.partial)],
        tasks=n,
        workers=workers,
        time=time,
        cpus_per_task=cpus_per_task,
        skip_completed=False,
        mem_per_cpu_gb=mem_per_cpu_gb,
        job_name=job_name,
        logging_dir=str(logs / "shards"),
        slurm_logs_folder=slurm_logs_folder or str(logs / "slurm" / "shards"),
        **common,
    )
    aggregate = TrackedSlurmExecutor(
        pipeline=[FinishRun(spec.partial, report)],
        tasks=1,
        workers=1,
        time=time,
        cpus_per_task=cpus_per_task,
        mem_per_cpu_gb=mem_per_cpu_gb,
        job_name=f"{job_name}_aggregate",
        logging_dir=str(logs / "aggregate"),
        slurm_logs_folder=slurm_logs_folder or str(logs / "slurm" / "aggregate"),
        depends=shards,
        **common,
    )
    return shards, aggregate


def _path_command() -> str:
    """The shell line that puts this interpreter's bin folder (a venv's: its python, launch_pickled_pipeline)
    first on a job's PATH."""
    import shlex
    import sys

    return f"export PATH={shlex.quote(str(Path(sys.executable).parent))}:$PATH"
