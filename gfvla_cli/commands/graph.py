"""`gfvla graph TRACKS --out GRAPHS.jsonl`: scene graphs (and optionally segments, plan, figure) from a tracks file."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from gfvla_data.errors import GfvlaError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "graph",
        help="extract per-frame scene graphs from a tracks file",
        description="Compute entropies, mutual information and interaction labels from a tracks file "
        "(.parquet or .csv, see docs/engine.md) and write one scene graph per frame as JSON lines.",
    )
    p.add_argument("tracks", type=Path, help="tracks file (.parquet or .csv)")
    p.add_argument(
        "--out", type=Path, required=True, help="output JSON-lines file, one scene graph per frame"
    )
    p.add_argument(
        "--segments", type=Path, help="also write primitives and subtasks as JSON (gfvla.segments/1)"
    )
    p.add_argument("--plan", type=Path, help="also write the chain-of-thought plan as JSON (gfvla.plan/1)")
    p.add_argument("--plot", type=Path, help="also draw the paper-style figure as a PNG")
    p.add_argument("--config", type=Path, help="engine config (YAML or JSON) overriding the defaults")
    p.add_argument("--resample-fps", type=float, help="resample the tracks to this constant fps first")
    p.add_argument("--instruction", default="", help="task instruction recorded in the plan")
    p.add_argument(
        "--truth",
        type=Path,
        help="ground-truth graphs (.jsonl, e.g. from 'gfvla tracks synth --truth'): "
        "print GRA (lenient and frame-exact) and where boundaries are off",
    )
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gfvla_data.config import EngineConfig
    from gfvla_data.pipeline import analyze
    from gfvla_data.scene_graph import write_graphs_jsonl
    from gfvla_data.tracks import read_tracks, resample_tracks
    from gfvla_viewer.plotting import curves_from_analysis, plot_figure

    outputs = [p for p in (args.out, args.segments, args.plan, args.plot) if p is not None]
    for p in outputs:
        if p.exists() and not args.force:
            raise GfvlaError(f"{p}: exists; choose another path or pass --force")
        if not p.parent.exists():
            raise GfvlaError(f"{p}: folder {p.parent} does not exist; create it first")
    if len(set(outputs)) != len(outputs):
        raise GfvlaError("--out, --segments, --plan and --plot must be different files")
    cfg = EngineConfig.from_file(args.config) if args.config else EngineConfig()
    if args.truth is not None and not args.truth.is_file():
        raise GfvlaError(
            f"{args.truth}: no such file; pass the ground-truth graphs (.jsonl) or leave out --truth"
        )
    t0 = time.perf_counter()
    tracks = read_tracks(args.tracks)
    if args.resample_fps:
        tracks = resample_tracks(tracks, args.resample_fps)
    analysis = analyze(tracks, cfg, instruction=args.instruction)
    write_graphs_jsonl(analysis.graphs, args.out)
    if args.segments:
        _write_json(args.segments, analysis.segmentation.to_dict())
    if args.plan:
        _write_json(args.plan, analysis.plan.to_dict())
    if args.plot:
        plot_figure(curves_from_analysis(analysis, title=args.instruction or args.tracks.name), args.plot)
    seg = analysis.segmentation
    print(
        f"{args.tracks}: {tracks.num_frames} frames at {tracks.fps:g} fps, {len(tracks.entities)} entities "
        "-> "
        f"{args.out} ({len(seg.primitives)} primitives, {len(seg.subtasks)} subtasks) in "
        f"{time.perf_counter() - t0:.2f} s",
        file=sys.stderr,
    )
    if args.truth:
        _print_accuracy(analysis, args.truth)
    return 0


def _print_accuracy(analysis, truth_path: Path) -> None:
    from gfvla_data import metrics
    from gfvla_data.evaluation import boundary_shifts, format_shift_table
    from gfvla_data.scene_graph import read_graphs_jsonl

    truth = read_graphs_jsonl(truth_path)
    half = analysis.features.window // 2
    lenient = metrics.graph_accuracy(analysis.graphs, truth, time_tol_frames=half)
    exact = metrics.graph_accuracy(analysis.graphs, truth)
    print(
        f"against {truth_path}: GRA {lenient:.3f} (edges within {half} frames), frame-exact GRA {exact:.3f}"
    )
    print(format_shift_table(boundary_shifts(analysis.graphs, truth, 2 * half)))


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(path)
