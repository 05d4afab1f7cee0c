"""The convert pipeline: sources -> a few chunk datasets (many sources each) -> the final dataset.

    gfvla convert demos SRC... --out DATASET --repo-id NAME [--backend aruco] [--config engine.yaml]
    gfvla convert trials BAG... --out DATASET --map recipes/<robot>.yaml

The run spec cuts the sources (in order) into contiguous chunks of at most `--chunk-episodes` sources, and into
a multiple of the worker count (slurm: tasks) so that every rank gets the same share. Worker rank r of W converts
chunks r, r+W, ...; each chunk is ONE LeRobot dataset holding its sources' episodes in source order. Layout while
running (`<out>.partial/`):

    run.json                       the run spec (`run_spec.RunSpec`): sources (index, path, key), chunks (source
                                   indices), dataset spec (roster, fps, cameras), engine config, reader options;
                                   --resume refuses a different spec and keeps the original chunks
    chunks/c<id>.partial/          the chunk being written (the writer's build directory)
    chunks/c<id>.json              the chunk's manifest: its sources, which were converted (frames), which skipped
                                   and why; written just before the chunk dataset is renamed into place
    chunks/c<id>/                  the complete chunk dataset (absent when every source of the chunk was
    skipped) chunks/c<id>.progress.json     sources finished so far in a chunk being written (progress bars
    only) logs/                          datatrove's logging_dir (task logs, stats)
    final/                         `aggregate_datasets` of several chunks in chunk order, then renamed to `<out>`

A chunk is complete when its manifest exists and, if it converted any source, its dataset directory too; both
appear by atomic renames (manifest first). With exactly one complete chunk holding episodes (one worker, up to
`--chunk-episodes` sources) that chunk IS the final dataset: it is validated and renamed to `<out>`, with no
aggregation. Several are aggregated into `final/` (LeRobot `aggregate_datasets`), which is then renamed.

Crash safety: a run killed at any point leaves complete chunks, at most one incomplete chunk per worker and maybe
`final/`. `--resume` discards incomplete chunks (manifest, build and dataset directories) and `final/`, keeps the
complete chunks, converts the rest and finishes again; since the run spec fixes the chunks and each holds contiguous
sources, the episode set and order are those of an uninterrupted run. `<key>` is sha256(resolved path, size,
mtime) of the source, so a source changed between runs changes the run spec (refused) rather than being silently
reused; the content sha256 is in every episode's `gf.provenance`.

The roster (the dataset-wide entity order every fixed-size feature uses) must be known before any chunk is written
(all chunks need the same features). It comes from `--entities FILE` or from the cheap pre-scan of `sources.py`.

Where each step lives: options and run.json `run_spec.py`; finding, keying, reading and pre-scanning sources
`sources.py`; one chunk `convert_chunk.py`; chunk states and manifests `chunk_manifest.py`; aggregation, repair
and the rename `finish.py`; the report `report.py`; the ranks and executors `scaleout.py`. This module runs them
in order.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path

from gfvla_conversion import lerobot_changes
from gfvla_conversion.common import schema as S
from gfvla_conversion.common.environment_errors import classify as classify_environment
from gfvla_conversion.common.errors import WriteFailure, one_line
from gfvla_conversion.readers.timebase import is_whole_fps
from gfvla_conversion.run.chunk_manifest import missing_chunks
from gfvla_conversion.run.finish import finish, remove_partial
from gfvla_conversion.run.output_lock import OutputLock
from gfvla_conversion.run.report import RunSummary
from gfvla_conversion.run.roster_file import read_roster_file
from gfvla_conversion.run.run_spec import ConvertOptions, PlannedSource, RunSpec, chunk_layout, spec_to_dict
from gfvla_conversion.run.sources import (
    expand_sources,
    reader_options,
    run_time_base,
    scan_sources,
    source_key,
)
from gfvla_conversion.write.background_import import WriterUnavailable, start_writer_imports
from gfvla_data.errors import GfvlaError

log = logging.getLogger(__name__)

__all__ = ["ConvertOptions", "RunSummary", "build_run_spec", "convert", "prepare"]


def build_run_spec(opts: ConvertOptions, write_here: bool = False) -> RunSpec:
    """Expand the sources, pre-scan them, fix the dataset spec. Raises GfvlaError (fail) or records skips.
    `write_here`: this process converts next, so the writer's modules are imported meanwhile (after the checks
    of the options and the source paths, so that their errors come at once)."""
    from gfvla_data.config import EngineConfig

    cfg = EngineConfig.from_file(opts.config) if opts.config else EngineConfig()
    cfg.validate()
    reader = reader_options(
        opts.kind,
        topic_map=opts.topic_map,
        backend=opts.backend,
        backend_options=opts.backend_options,
        stamp_tolerance_s=opts.stamp_tolerance_s,
    )
    time_base = run_time_base(opts.kind, reader, opts.fps)
    paths = expand_sources(opts.kind, opts.sources)
    sources = [PlannedSource(i, str(p.resolve()), source_key(p)) for i, p in enumerate(paths)]
    explicit = read_roster_file(opts.entities) if opts.entities else None
    if write_here:
        start_writer_imports()
    scan = scan_sources(opts.kind, sources, reader, time_base, opts.on_error, opts.progress)
    roster = explicit or scan.roster()
    fps = scan.first.fps
    if not is_whole_fps(fps):
        raise GfvlaError(
            f"{paths[0]}: {fps} fps is not a whole number, which LeRobot needs; resample the sources "
            "(trials: set fps in the topic map)"
        )
    spec = S.DatasetSpec(
        roster=roster,
        fps=int(fps),
        cameras=tuple(scan.first.cameras),
        planar=bool(cfg.planar),
        robot_type=opts.robot_type or S.DEFAULT_ROBOT_TYPE,
        vcodec=opts.vcodec,
    )
    S.build_features(spec)  # refuse bad names now
    return RunSpec(
        kind=opts.kind,
        out=str(opts.out.resolve()),
        repo_id=opts.repo_id or f"local/{opts.out.name}",
        on_error=opts.on_error,
        sources=sources,
        spec=spec_to_dict(spec),
        engine_config=cfg.to_dict(),
        reader=reader,
        time_base=time_base,
        encoder_threads=opts.encoder_threads,
        encoding=opts.encoding.to_dict(),
        probe_skips=scan.skips,
        # every source, probe-skipped ones too (a chunk skips them): a resume whose pre-scan reads a
        # source the first one could not still finds it in a chunk
        chunks=chunk_layout([s.index for s in sources], opts.chunk_episodes, opts.tasks or opts.workers),
    )


def prepare(opts: ConvertOptions, write_here: bool = False) -> RunSpec:
    """Refuse an existing output; start a fresh run or continue one (--resume). `write_here`: see
    `build_run_spec`."""
    out, partial = opts.out, opts.partial
    if (
        opts.resume
        and partial.exists()
        and (partial / "run.json").exists()
        and out.exists()
        and not (partial / "final").exists()
    ):
        # killed after renaming the final dataset -> out but before removing the partial directory: it is complete
        remove_partial(partial)
        raise _AlreadyDone(out)
    if out.exists():
        raise GfvlaError(f"{out}: already exists; choose a new --out or remove it")
    if partial.exists():
        if not opts.resume:
            raise GfvlaError(
                f"{partial}: left by an interrupted conversion; rerun the same command with --resume, "
                "or remove it to start over"
            )
        old = RunSpec.load(partial)
        new = build_run_spec(opts, write_here)
        if old.identity() != new.identity():
            diff = sorted(k for k in new.identity() if new.identity()[k] != old.identity().get(k))
            raise GfvlaError(
                f"{partial}: was started with other {', '.join(diff)}; rerun the original command with "
                f"--resume, or remove {partial} to start over"
            )
        old.on_error, old.encoder_threads = opts.on_error, opts.encoder_threads
        old.encoding = opts.encoding.to_dict()
        old.probe_skips = new.probe_skips
        old.save()
        return old
    if opts.resume:
        log.info("%s: nothing to resume; starting a new conversion", partial)
    spec = build_run_spec(opts, write_here)
    spec.chunks_dir.mkdir(parents=True, exist_ok=True)
    spec.save()
    return spec


class _AlreadyDone(Exception):
    def __init__(self, out: Path):
        self.out = out


def convert(opts: ConvertOptions) -> RunSummary:
    """Run a whole conversion locally: rank 0 in this process, ranks 1.. (if any) on datatrove's local
    executor in a child process (`scaleout.run_local`). LeRobot's parts that gfvla makes faster are replaced
    while it runs and are LeRobot's own again when it returns (`lerobot_changes.installed`)."""
    changes = lerobot_changes.for_encoding(opts.encoding.streaming)
    with lerobot_changes.installed(changes, now=False):  # replaced once the writer's modules are imported
        return _convert(opts)


def _convert(opts: ConvertOptions) -> RunSummary:
    from gfvla_conversion.run import scaleout

    t0 = time.perf_counter()
    try:
        lock = OutputLock(
            opts.out
        ).acquire()  # one run per output: a second one would discard this one's chunks
    except OSError as exc:
        raise classify_environment(exc, opts.out.parent, probe=False) or exc from None
    try:
        try:
            spec = prepare(opts, write_here=True)
        except _AlreadyDone as done:
            rep = json.loads(opts.report_path.read_text()) if opts.report_path.exists() else {}
            return RunSummary(
                done.out,
                rep.get("sources", 0),
                rep.get("episodes", 0),
                rep.get("frames", 0),
                rep.get("skipped", []),
                time.perf_counter() - t0,
                0,
                opts.report_path,
                rep.get("low_detection", []),
                rep.get("stamp_order", []),
            )
        except GfvlaError:
            raise
        except Exception as exc:  # noqa: BLE001 -- a machine failure or a bug while planning: one line
            raise classify_environment(exc, opts.partial, probe=False) or GfvlaError(
                f"{opts.partial}: {one_line(exc)} while planning the run; rerun the same command "
                "(with --resume if it exists)"
            ) from None
        try:
            results = scaleout.run_local(spec, workers=opts.workers, progress=opts.progress)
            missing = missing_chunks(spec)
            if missing:
                first = spec.sources[spec.chunks[missing[0]][0]].path
                raise GfvlaError(
                    f"{spec.partial}: {len(missing)} chunk(s) were not converted (first from {first}); "
                    "see the task logs in logs/ and rerun with --resume"
                )
            report = finish(spec, opts.report_path)
        except Exception as exc:
            if isinstance(
                exc, WriterUnavailable
            ):  # the installation's fault, not the machine's or a source's
                if not any(spec.manifest_file(c).is_file() for c in range(len(spec.chunks))):
                    shutil.rmtree(spec.partial, ignore_errors=True)  # nothing converted: nothing to keep
                    raise
                raise GfvlaError(
                    f"{exc} with --resume ({spec.partial} keeps the chunks converted so far)"
                ) from None
            # A machine failure keeps the run's state, whatever --on-error says: --resume continues it.
            env = classify_environment(exc, spec.partial)
            if env is not None:
                raise env from None
            if isinstance(exc, WriteFailure):
                raise  # the state is kept for --resume, whatever --on-error says
            if not isinstance(exc, GfvlaError):  # a bug: one line, and the state kept for --resume
                raise GfvlaError(
                    f"{spec.partial}: {one_line(exc)}; the run stopped and kept its state: rerun "
                    "the same command with --resume"
                ) from exc
            if opts.on_error == "fail":
                shutil.rmtree(spec.partial, ignore_errors=True)  # nothing half-written
            raise
    finally:
        lock.release()
    return RunSummary(
        Path(spec.out),
        len(spec.sources),
        report["episodes"],
        report["frames"],
        report["skipped"],
        time.perf_counter() - t0,
        sum(r.status == "converted" for r in results),
        opts.report_path,
        report.get("low_detection", []),
        report.get("stamp_order", []),
    )
