"""`gfvla tracks check|resample|synth`: inspect, resample and generate tracks files."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gfvla_data.errors import GfvlaError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tracks",
        help="check, resample or generate tracks files",
        description="Tools for the engine's tracks format (docs/engine.md, 'Tracks format').",
    )
    tsub = p.add_subparsers(dest="tracks_command", metavar="ACTION", required=True)

    c = tsub.add_parser("check", help="validate a tracks file and print a summary as JSON")
    c.add_argument("tracks", type=Path)
    c.set_defaults(func=run_check)

    r = tsub.add_parser(
        "resample",
        help="resample a tracks file onto a constant fps grid",
        description="Linear interpolation for positions, slerp for orientations; grid times whose "
        "neighbouring valid samples are more than --max-gap apart stay masked (never invented).",
    )
    r.add_argument("tracks", type=Path)
    r.add_argument("--fps", type=float, required=True)
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--max-gap", type=float, default=0.25, help="seconds (default 0.25)")
    r.add_argument("--force", action="store_true")
    r.set_defaults(func=run_resample)

    s = tsub.add_parser(
        "synth", help="write a synthetic demo's tracks (and its ground truth) for trying the engine"
    )
    s.add_argument(
        "scenario",
        help="pick_place | pass_by | resting_hand | stacking | two_hands | tower_of_three | "
        "handover_place | handover_direct | slow_place | regrasp | push",
    )
    s.add_argument("--out", type=Path, required=True, help="tracks file (.parquet or .csv)")
    s.add_argument("--truth", type=Path, help="also write ground-truth graphs (.jsonl) here")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--noise", type=float, default=0.0, help="Gaussian position noise per axis, metres")
    s.add_argument("--drop", type=float, default=0.0, help="fraction of entity-frames masked at random")
    s.add_argument("--force", action="store_true")
    s.set_defaults(func=run_synth)


def _check_out(path: Path, force: bool) -> None:
    if path.exists() and not force:
        raise GfvlaError(f"{path}: exists; choose another path or pass --force")


def run_check(args) -> int:
    from gfvla_data.tracks import read_tracks

    t = read_tracks(args.tracks)
    summary = {
        "file": str(args.tracks),
        "frames": t.num_frames,
        "fps": round(t.fps, 6),
        "duration_s": round(float(t.timestamp[-1] - t.timestamp[0]), 6),
        "entities": [
            {
                "entity": e.name,
                "kind": e.kind,
                "label": e.label,
                "valid_fraction": round(float(t.valid[:, j].mean()), 4),
            }
            for j, e in enumerate(t.entities)
        ],
    }
    print(json.dumps(summary))
    return 0


def run_resample(args) -> int:
    from gfvla_data.tracks import read_tracks, resample_tracks, write_tracks

    _check_out(args.out, args.force)
    t = resample_tracks(read_tracks(args.tracks), args.fps, max_gap_s=args.max_gap)
    write_tracks(t, args.out)
    print(f"{args.out}: {t.num_frames} frames at {t.fps:g} fps")
    return 0


def run_synth(args) -> int:
    from gfvla_data.graphs import build_graphs
    from gfvla_data.scene_graph import write_graphs_jsonl
    from gfvla_data.tracks import write_tracks
    from gfvla_reproduce.synthetic import make_demo

    _check_out(args.out, args.force)
    if args.truth:
        _check_out(args.truth, args.force)
    demo = make_demo(args.scenario, seed=args.seed, noise_m=args.noise, drop_rate=args.drop)
    write_tracks(demo.tracks, args.out)
    if args.truth:
        write_graphs_jsonl(build_graphs(demo.truth_tracks, demo.truth_labels), args.truth)
    print(f"{args.out}: synthetic '{args.scenario}' ({demo.tracks.num_frames} frames): {demo.instruction}")
    return 0
