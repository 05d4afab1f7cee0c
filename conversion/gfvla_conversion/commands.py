"""`gfvla convert demos`, `gfvla convert trials` and `gfvla enrich` (registered by gfvla_conversion.cli)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from gfvla_conversion.common.schema import DEFAULT_VCODEC
from gfvla_conversion.readers.stamps import DEFAULT_STAMP_TOLERANCE_S
from gfvla_conversion.write.encoding import (
    DEFAULT_DEPTH_CTU,
    DEFAULT_DEPTH_PRESET,
    DEFAULT_DEPTH_RD,
    DEPTH_CTU_SIZES,
    DEPTH_RD_LEVELS,
)
from gfvla_data.errors import GfvlaError


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="the dataset to create (must not exist)")
    p.add_argument("--repo-id", default=None, help="the dataset's repo id (default local/<out name>)")
    p.add_argument(
        "--config", type=Path, default=None, help="engine config YAML/JSON (default: paper defaults)"
    )
    p.add_argument(
        "--entities",
        type=Path,
        default=None,
        help="roster YAML 'entities: {hands: [...], objects: [...]}' (default: pre-scan the sources)",
    )
    p.add_argument(
        "--on-error",
        choices=["skip", "fail"],
        default="skip",
        help="skip: convert the rest and report every skipped source (default); fail: stop at the "
        "first bad source with nothing written",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run (<out>.partial) of the same command",
    )
    p.add_argument(
        "--vcodec",
        default=DEFAULT_VCODEC,
        help=f"video codec (default {DEFAULT_VCODEC}; libsvtav1 = LeRobot's default)",
    )
    p.add_argument("--robot-type", default=None, help="info.json robot_type (default gfvla_dual_arm)")
    p.add_argument("--report", type=Path, default=None, help="skip report JSON (default <out>.report.json)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    g = p.add_argument_group("scale-out")
    g.add_argument(
        "--workers",
        type=int,
        default=1,
        help="sources converted at once on this machine (datatrove local executor when > 1)",
    )
    g.add_argument(
        "--depth-preset",
        default=DEFAULT_DEPTH_PRESET,
        metavar="PRESET",
        help=f"x265 preset of the lossless depth videos (default {DEFAULT_DEPTH_PRESET}; the frames are "
        "bit-exact at every preset, slower ones only make smaller files)",
    )
    g.add_argument(
        "--depth-ctu",
        default=str(DEFAULT_DEPTH_CTU),
        choices=[*map(str, DEPTH_CTU_SIZES), "preset"],
        help=f"x265's largest coding unit in the depth videos, px (default {DEFAULT_DEPTH_CTU}: about a "
        "third faster than the preset's 32 or 64 for files about 8 %% larger; 'preset': the preset's)",
    )
    g.add_argument(
        "--depth-rd",
        default=str(DEFAULT_DEPTH_RD),
        choices=[*map(str, DEPTH_RD_LEVELS), "preset"],
        help=f"x265's rate-distortion level in the depth videos (default {DEFAULT_DEPTH_RD}: about 6 %% less "
        "CPU than ultrafast's 2 for files under 1 %% larger; 'preset': the preset's)",
    )
    g.add_argument(
        "--depth-gop",
        type=int,
        default=None,
        metavar="N",
        help="keyframe interval of the depth videos, frames (default: LeRobot's 2). Longer: faster "
        "conversion and smaller files, slower random access when training (up to N-1 more frames "
        "decoded per sample)",
    )
    g.add_argument(
        "--encoder-threads",
        type=int,
        default=None,
        help="threads per video encoder (default: the codec's choice; 1 when workers fill the cores)",
    )
    g.add_argument(
        "--chunk-episodes",
        type=int,
        default=None,
        metavar="K",
        help="sources per chunk dataset, at most (default convert.DEFAULT_CHUNK_EPISODES = 100); a "
        "resumed run keeps its chunks",
    )
    g.add_argument(
        "--executor",
        choices=["local", "slurm"],
        default="local",
        help="slurm: submit one array task per shard plus an aggregation job (sbatch)",
    )
    g.add_argument("--partition", default=None, help="slurm partition (required with --executor slurm)")
    g.add_argument("--time", default="04:00:00", help="slurm time limit per task")
    g.add_argument("--tasks", type=int, default=None, help="slurm array tasks (default: one per chunk)")
    g.add_argument("--cpus-per-task", type=int, default=2)
    g.add_argument("--mem-per-cpu-gb", type=int, default=4)
    g.add_argument("--qos", default="normal")
    g.add_argument("--venv-path", default=None, help="activate script sourced in each slurm task")
    g.add_argument("--job-name", default="gfvla_convert")
    g.add_argument(
        "--wait",
        action="store_true",
        help="slurm: stay until the jobs end (progress bar), then print the result, or which shard failed "
        "and why (exit 2)",
    )


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    conv = subparsers.add_parser(
        "convert",
        help="convert demo folders or robot trial bags into an enriched LeRobot dataset",
        description="Each source is read, analysed by the engine and written into a chunk dataset (up to "
        "--chunk-episodes sources each, at least one per worker) under <out>.partial/chunks; one chunk "
        "becomes <out> as it is, several are aggregated (LeRobot aggregate_datasets) into <out>. "
        "A run killed at any point continues with --resume.",
    )
    sub = conv.add_subparsers(dest="source_kind", metavar="KIND", required=True)
    d = sub.add_parser("demos", help="human demonstration folders (docs/raw_formats.md)")
    d.add_argument(
        "sources", nargs="+", type=Path, metavar="SRC", help="demo folders, or folders holding several"
    )
    d.add_argument(
        "--backend",
        default="aruco",
        help="perception back-end: aruco, mediapipe, sam2, rgbd_blocks, tracks or a+b",
    )
    d.add_argument(
        "--backend-options",
        default=None,
        help='JSON {backend: {option: value}}, e.g. \'{"mediapipe": {"camera": "top"}}\'',
    )
    d.add_argument(
        "--fps",
        type=float,
        default=None,
        help="the dataset's fps, a divisor of the video's: 5 = one frame per env step of the block world "
        "(training; action = the hand pose one frame later, engine features from the full video "
        "rate); default: the video's fps",
    )
    _common(d)
    d.set_defaults(func=run_convert, kind="demos")
    t = sub.add_parser("trials", help="ROS 2 trial bags (.mcap files or rosbag2 folders)")
    t.add_argument(
        "sources",
        nargs="+",
        type=Path,
        metavar="BAG",
        help=".mcap files, rosbag2 folders, or folders of them",
    )
    t.add_argument(
        "--map",
        type=Path,
        required=True,
        dest="topic_map",
        help="topic map, e.g. recipes/gfvla_sim_trials.yaml",
    )
    t.add_argument(
        "--fps",
        type=float,
        default=None,
        help="the dataset's fps, a divisor of the topic map's fps: 5 = one frame per command of the "
        "block world's 5 Hz control (the training path: frames at the command instants, engine "
        "features still from the source rate); default: the map's dataset_fps, else its fps",
    )
    t.add_argument(
        "--stamp-tolerance",
        type=float,
        default=DEFAULT_STAMP_TOLERANCE_S,
        metavar="SECONDS",
        dest="stamp_tolerance_s",
        help="how far a header stamp may lie behind one logged before it in the same stream (driver jitter, "
        "several publishing threads); such messages are put in stamp order and counted in the report and "
        f"the episode's provenance, further back the bag is refused (default {DEFAULT_STAMP_TOLERANCE_S:g} "
        "s; 0: refuse any message out of order)",
    )
    _common(t)
    t.set_defaults(func=run_convert, kind="trials")

    e = subparsers.add_parser(
        "enrich",
        help="add the gfvla columns to an existing LeRobot v3 dataset (e.g. from lerobot-record)",
        description="Writes a new dataset: the input's frames plus the gf.* columns, "
        "observation.scene_graph, "
        "language rows and meta/episodes columns, computed from per-episode tracks.",
    )
    e.add_argument(
        "dataset",
        type=Path,
        help="root of the LeRobot v3 dataset to enrich (left unchanged), or a Hub "
        "repo id user/name[@revision]",
    )
    e.add_argument(
        "--tracks",
        type=Path,
        required=True,
        help="a folder of episode_<N>.parquet (or .csv) tracks files, one per episode",
    )
    e.add_argument("--out", type=Path, required=True, help="the new dataset (must not exist)")
    e.add_argument("--repo-id", default=None)
    e.add_argument("--config", type=Path, default=None, help="engine config YAML/JSON")
    e.add_argument("--entities", type=Path, default=None, help="roster YAML (default: union of the tracks)")
    e.add_argument(
        "--on-error",
        choices=["skip", "fail"],
        default="fail",
        help="an episode without usable tracks: fail (default) or drop it and report it",
    )
    e.set_defaults(func=run_enrich)


def _backend_options(text: str | None) -> dict:
    if not text:
        return {}
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GfvlaError(
            f'--backend-options: not JSON ({exc.msg}); pass e.g. \'{{"tracks": {{"path": "t.parquet"}}}}\''
        ) from None
    if not isinstance(d, dict) or not all(isinstance(v, dict) for v in d.values()):
        raise GfvlaError("--backend-options: must be a JSON object {backend: {option: value}}")
    return d


def options_from_args(args: argparse.Namespace):
    from gfvla_conversion.run.convert import ConvertOptions
    from gfvla_conversion.write.encoding import EncodingOptions

    return ConvertOptions(
        kind=args.kind,
        sources=args.sources,
        out=args.out,
        repo_id=args.repo_id,
        on_error=args.on_error,
        resume=args.resume,
        backend=getattr(args, "backend", "aruco"),
        backend_options=_backend_options(getattr(args, "backend_options", None)),
        topic_map=getattr(args, "topic_map", None),
        stamp_tolerance_s=getattr(args, "stamp_tolerance_s", DEFAULT_STAMP_TOLERANCE_S),
        fps=getattr(args, "fps", None),
        config=args.config,
        entities=args.entities,
        vcodec=args.vcodec,
        robot_type=args.robot_type,
        workers=args.workers,
        encoder_threads=args.encoder_threads,
        encoding=EncodingOptions(
            depth_preset=args.depth_preset,
            depth_ctu=None if args.depth_ctu == "preset" else int(args.depth_ctu),
            depth_rd=None if args.depth_rd == "preset" else int(args.depth_rd),
            depth_gop=args.depth_gop,
        ),
        **({"chunk_episodes": args.chunk_episodes} if args.chunk_episodes is not None else {}),
        tasks=args.tasks if args.executor == "slurm" else None,
        report=args.report,
        progress=not args.no_progress,
    )


def run_convert(args: argparse.Namespace) -> int:
    from gfvla_conversion.run.convert import convert
    from gfvla_conversion.run.report import print_run
    from gfvla_conversion.write.background_import import conversion_only_process

    if getattr(args, "own_process", False):  # the `gfvla` executable: the process ends with the conversion
        conversion_only_process()
    opts = options_from_args(args)
    if args.executor == "slurm":
        return submit_slurm(opts, args)
    try:
        summary = convert(opts)
    except KeyboardInterrupt:
        if opts.partial.exists():
            print(
                f"gfvla convert: interrupted; {opts.partial} keeps what was converted: rerun the same "
                "command "
                "with --resume to continue",
                file=sys.stderr,
            )
        else:
            print("gfvla convert: interrupted before anything was written", file=sys.stderr)
        return 130
    print_run(summary)
    return 0


def submit_slurm(opts, args: argparse.Namespace, launch: bool = True):
    """Plan the run here (pre-scan, run.json), then submit the shard array job and the aggregation job."""
    from gfvla_conversion.run.convert import prepare
    from gfvla_conversion.run.scaleout import slurm_executors

    if not args.partition:
        raise GfvlaError("--executor slurm: pass --partition <name> (sinfo lists them)")
    spec = prepare(opts)
    shards, aggregate = slurm_executors(
        spec,
        partition=args.partition,
        time=args.time,
        tasks=args.tasks,
        workers=-1 if args.workers == 1 else args.workers,
        cpus_per_task=args.cpus_per_task,
        mem_per_cpu_gb=args.mem_per_cpu_gb,
        qos=args.qos,
        job_name=args.job_name,
        venv_path=args.venv_path,
        report=opts.report_path,
    )
    if not launch:
        return spec, shards, aggregate
    jobs = submit(shards, aggregate, args.partition)
    print(
        f"submitted {shards.job_name} (job {shards.job_id}, {shards.tasks} task(s)) and {aggregate.job_name} "
        f"(job {aggregate.job_id}); the dataset appears at {spec.out}; rerun with --resume after a failure",
        file=sys.stderr,
    )
    if not args.wait:
        return 0
    return wait_and_report(jobs, spec, opts)


def submit(shards, aggregate, partition: str):
    """Submit the shard array and the finishing job (datatrove's logging quieted); a submission that fails
    half-way cancels what it had submitted."""
    from gfvla_conversion.run.scaleout import quiet_datatrove
    from gfvla_conversion.run.slurm_jobs import SubmittedRun, cancel, submission_failure

    quiet_datatrove()
    try:
        aggregate.run()  # submits the shards first (the finishing job depends on them)
    except Exception as exc:  # noqa: BLE001 -- sbatch's failures, told in one line
        cancel(tuple(str(j) for j in (shards.job_id, shards.merge_stats_job_id, aggregate.job_id) if j))
        raise submission_failure(exc, partition) from None
    return SubmittedRun(
        shards=str(shards.job_id),
        shard_tasks=shards.tasks,
        finish=str(aggregate.job_id),
        others=tuple(str(j) for j in (shards.merge_stats_job_id, aggregate.merge_stats_job_id) if j),
        shard_logs=Path(shards.slurm_logs_folder),
        finish_logs=Path(aggregate.slurm_logs_folder),
    )


def wait_and_report(jobs, spec, opts) -> int:
    """--wait: block until the run's jobs end; the result table, or one line naming the failed shard."""
    import time

    from gfvla_conversion.run.report import RunSummary, print_run
    from gfvla_conversion.run.slurm_jobs import wait_for

    t0 = time.perf_counter()
    try:
        verdict = wait_for(jobs, spec, progress=opts.progress)
    except KeyboardInterrupt:
        print(
            f"gfvla convert: stopped waiting; the jobs go on (squeue --jobs={','.join(jobs.ids)})",
            file=sys.stderr,
        )
        return 130
    if not verdict.ok:
        raise GfvlaError(verdict.message)
    rep = json.loads(opts.report_path.read_text())
    print_run(
        RunSummary(
            Path(spec.out),
            rep["sources"],
            rep["episodes"],
            rep["frames"],
            rep["skipped"],
            time.perf_counter() - t0,
            rep["episodes"],
            opts.report_path,
            rep.get("low_detection", []),
        )
    )
    return 0


def run_enrich(args: argparse.Namespace) -> int:
    from gfvla_conversion.hub.dataset_source import resolve_dataset
    from gfvla_conversion.run.enrich import enrich
    from gfvla_conversion.run.report import skipped_table

    src = resolve_dataset(args.dataset)
    res = enrich(
        src.root,
        args.tracks,
        args.out,
        repo_id=args.repo_id,
        config=args.config,
        entities=args.entities,
        on_error=args.on_error,
        source=src.to_dict() if src.is_hub else None,
    )
    if res.skipped:
        print(f"{len(res.skipped)} episode(s) dropped:")
        print(skipped_table(res.skipped))
    print(f"{res.out}: {res.episodes} episode(s), {res.frames} frame(s) enriched in {res.seconds:.1f} s")
    return 0
