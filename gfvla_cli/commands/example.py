"""`gfvla example`: the README's main job on built-in examples.

Stage "engine": synthetic demos of every scenario with 2 mm position noise and 1 % dropped frames -> tracks ->
scene graphs, segments, plans -> metrics against the exact ground truth, a paper-style PNG per scenario, and a
summary table.

Stage "sim" (when the simulated world, lerobot_env_gfvla, is installed): record a few human demonstrations and
dual-arm robot trials in the MuJoCo block world, convert both into enriched LeRobot datasets (ArUco perception
for the demos, the shipped topic map for the trials), validate them, and score the converted demos against the
recordings' ground truth (detection, position error, GRA, TSA, PC, OA). Then the first demo once more without
block markers (`+no_markers`: the same seed, motions and physics, plain coloured blocks), converted with the
marker-free back-end (`rgbd_blocks+aruco`: blocks from colour and depth, hands from their palm markers) and
scored beside ArUco's on the marked recording.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from gfvla_data.errors import GfvlaError

EXAMPLE_NOISE_M = 0.002
EXAMPLE_DROP_RATE = 0.01
SIM_TASK = "spatial_next_to"
SIM_SIZE = (
    "640",
    "480",
)  # width, height of the recordings (ArUco needs ~15 px markers: 320x240 loses the side ones)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "example",
        help="run the main job on built-in examples and print the metrics",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument(
        "--out", type=Path, default=Path("example_output"), help="output folder (replaced if it exists)"
    )
    p.add_argument("--seeds", type=int, default=3, help="synthetic demos per scenario (default 3)")
    p.add_argument(
        "--sim-task", default=SIM_TASK, help=f"simulated task for the sim stage (default {SIM_TASK})"
    )
    p.add_argument("--sim-episodes", type=int, default=2, help="demos and trials recorded (default 2 each)")
    p.add_argument("--no-sim", action="store_true", help="run only the engine stage")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.seeds < 1:
        raise GfvlaError(f"--seeds {args.seeds}: must be at least 1")
    out: Path = args.out
    if out.exists():
        if not (out / "summary.json").exists() and any(out.iterdir()):
            raise GfvlaError(f"{out}: exists and was not written by 'gfvla example'; choose another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    t0 = time.perf_counter()
    summary = {"engine": run_engine_stage(out / "engine", args.seeds)}
    if not args.no_sim and _sim_installed():
        summary["sim"] = run_sim_stage(out / "sim", args.sim_task, args.sim_episodes)
    summary["seconds"] = round(time.perf_counter() - t0, 2)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(
        f"\nwrote {out}/ (summary.json, engine/*/ graphs, plans, figures"
        + (", sim/ recordings and datasets" if "sim" in summary else "")
        + f") in {summary['seconds']} s"
    )
    return 0


def _sim_installed() -> bool:
    import importlib.util

    if importlib.util.find_spec("lerobot_env_gfvla") is None:
        print("sim: lerobot_env_gfvla is not installed; skipping the simulated recordings", file=sys.stderr)
        return False
    return True


def _gfvla(*argv: str) -> None:
    """Run one gfvla subcommand in-process; a failure stops the example with that command's message."""
    from gfvla_cli.main import main

    print(f"\n$ gfvla {' '.join(argv)}", file=sys.stderr, flush=True)
    rc = main(list(argv))
    if rc != 0:
        raise GfvlaError(f"'gfvla {' '.join(argv)}' exited {rc}; see its message above")


def run_sim_stage(out: Path, task: str, episodes: int) -> dict:
    from gfvla_conversion.check.quality import print_table, score_dataset
    from gfvla_data.online import online_config

    out.mkdir(parents=True)
    w, h = SIM_SIZE
    t0 = time.perf_counter()
    n = str(episodes)
    _gfvla(
        "sim",
        "record-demos",
        "--task",
        task,
        "--episodes",
        n,
        "--out",
        str(out / "demos"),
        "--width",
        w,
        "--height",
        h,
    )
    _gfvla(
        "sim",
        "record-trials",
        "--task",
        task,
        "--episodes",
        n,
        "--out",
        str(out / "trials"),
        "--width",
        w,
        "--height",
        h,
    )
    recorded = time.perf_counter()
    _gfvla(
        "convert",
        "demos",
        str(out / "demos"),
        "--out",
        str(out / "demos_dataset"),
        "--repo-id",
        "gfvla/example_demos",
        "--no-progress",
    )
    _gfvla(
        "convert",
        "trials",
        str(out / "trials"),
        "--out",
        str(out / "trials_dataset"),
        "--repo-id",
        "gfvla/example_trials",
        "--map",
        str(_recipe("gfvla_sim_trials.yaml")),
        "--no-progress",
    )
    converted = time.perf_counter()
    _gfvla("validate", str(out / "demos_dataset"), "--quiet")
    _gfvla("validate", str(out / "trials_dataset"), "--quiet")
    print("\nconverted demos against the recordings' ground truth:")
    rows = score_dataset(out / "demos_dataset")
    print_table(rows)
    print("\nthe same converted demos, the online engine (lookahead 0) re-run on their tracks:")
    online_rows = score_dataset(out / "demos_dataset", engine=online_config())
    print_table(online_rows)
    marker_free = run_marker_free_stage(out, task, rows[0])
    return {
        "task": task,
        "episodes": episodes,
        "size": f"{w}x{h}",
        "seconds": {
            "record": round(recorded - t0, 1),
            "convert": round(converted - recorded, 1),
            "validate_and_score": round(time.perf_counter() - converted, 1),
        },
        "demos": [r.to_dict() for r in rows],
        "mean": {k: float(np.mean([getattr(r, k) for r in rows])) for k in ("gra", "gra_exact", "tsa")},
        "online": {
            "demos": [r.to_dict() for r in online_rows],
            "mean": {
                k: float(np.mean([getattr(r, k) for r in online_rows])) for k in ("gra", "gra_exact", "tsa")
            },
        },
        "marker_free": marker_free,
    }


MARKER_FREE_BACKEND = "rgbd_blocks+aruco"


def run_marker_free_stage(out: Path, task: str, aruco_row) -> dict:
    """The first demo recorded again without block markers, converted with the marker-free back-end and scored
    beside ArUco's row of the marked recording."""
    from gfvla_conversion.check.quality import score_dataset
    from gfvla_data.tracks import read_tracks

    w, h = SIM_SIZE
    t0 = time.perf_counter()
    _gfvla(
        "sim",
        "record-demos",
        "--task",
        f"{task}+no_markers",
        "--episodes",
        "1",
        "--out",
        str(out / "demos_no_markers"),
        "--width",
        w,
        "--height",
        h,
    )
    _gfvla(
        "convert",
        "demos",
        str(out / "demos_no_markers"),
        "--out",
        str(out / "demos_no_markers_dataset"),
        "--repo-id",
        "gfvla/example_demos_no_markers",
        "--backend",
        MARKER_FREE_BACKEND,
        "--no-progress",
    )
    [row] = score_dataset(out / "demos_no_markers_dataset")
    marked = read_tracks(Path(aruco_row.source) / "ground_truth" / "tracks.parquet")
    plain = read_tracks(Path(row.source) / "ground_truth" / "tracks.parquet")
    same = marked.position.shape == plain.position.shape
    truth_gap = float(np.abs(marked.position - plain.position).max()) if same else float("inf")
    print(
        f"\nthe same demo with and without block markers (the two recordings' truth differs by at most "
        f"{truth_gap * 1000:.2g} mm):"
    )
    _print_comparison([("aruco (markers)", aruco_row), (f"{MARKER_FREE_BACKEND} (no markers)", row)])
    return {
        "backend": MARKER_FREE_BACKEND,
        "truth_max_difference_m": truth_gap,
        "seconds": round(time.perf_counter() - t0, 1),
        "aruco": _perception_figures(aruco_row),
        "rgbd_blocks": _perception_figures(row),
    }


def _perception_figures(row) -> dict:
    return {
        "detection_rate": row.detection_rate,
        "median_position_error_m": row.median_position_error_m,
        "median_yaw_error_deg": float(np.degrees(row.median_yaw_error_rad)),
        "gra": row.gra,
        "gra_exact": row.gra_exact,
        "tsa": row.tsa,
    }


def _print_comparison(rows: list[tuple[str, object]]) -> None:
    from gfvla_data.text_table import Column, render_table

    cols = [Column("perception", "<", 34)] + [
        Column(c, ">", 8, gap=1) for c in ("detect", "pos err", "yaw err", "GRA", "GRA ex", "TSA")
    ]
    cells = [
        [
            name,
            f"{r.detection_rate:.1%}",
            f"{r.median_position_error_m * 1000:.1f}mm",
            f"{np.degrees(r.median_yaw_error_rad):.1f}deg",
            f"{r.gra:.3f}",
            f"{r.gra_exact:.3f}",
            f"{r.tsa:.2f}",
        ]
        for name, r in rows
    ]
    print("\n".join(render_table(cols, cells, rule="line", trim=True)))


def _recipe(name: str) -> Path:
    """A shipped recipe: from the checkout (editable install) or the current folder."""
    here = Path(__file__).resolve().parents[2] / "recipes" / name
    return here if here.exists() else Path("recipes") / name


def run_engine_stage(out: Path, seeds: int) -> dict:
    from gfvla_data.evaluation import (
        boundary_shifts,
        evaluate,
        format_shift_table,
        merge_shifts,
        shift_summary,
    )
    from gfvla_data.graphs import build_graphs
    from gfvla_data.pipeline import analyze
    from gfvla_data.scene_graph import write_graphs_jsonl
    from gfvla_data.tracks import write_tracks
    from gfvla_reproduce.synthetic import SCENARIOS, make_demo
    from gfvla_viewer.plotting import curves_from_analysis, plot_figure

    out.mkdir(parents=True)
    print(
        f"engine: {len(SCENARIOS)} synthetic scenarios x {seeds} seeds, noise {EXAMPLE_NOISE_M * 1000:g} mm, "
        f"{EXAMPLE_DROP_RATE:.0%} dropped frames",
        file=sys.stderr,
    )
    rows, shifts, demos = [], [], []
    for scenario in SCENARIOS:
        scores = []
        for seed in range(seeds):
            demo = make_demo(scenario, seed=seed, noise_m=EXAMPLE_NOISE_M, drop_rate=EXAMPLE_DROP_RATE)
            demos.append(demo)
            analysis = analyze(demo.tracks, instruction=demo.instruction)
            truth = build_graphs(demo.truth_tracks, demo.truth_labels)
            scores.append(evaluate(analysis, truth, demo.truth_subtasks, demo.truth_plan).to_dict())
            shifts.append(boundary_shifts(analysis.graphs, truth, analysis.features.window))
            if seed == 0:
                d = out / scenario
                d.mkdir()
                write_tracks(demo.tracks, d / "tracks.parquet")
                write_graphs_jsonl(analysis.graphs, d / "graphs.jsonl")
                write_graphs_jsonl(truth, d / "truth_graphs.jsonl")
                (d / "segments.json").write_text(json.dumps(analysis.segmentation.to_dict(), indent=2))
                (d / "plan.json").write_text(json.dumps(analysis.plan.to_dict(), indent=2))
                plot_figure(
                    curves_from_analysis(analysis, title=f"{scenario}: {demo.instruction}"), d / "figure.png"
                )
        row = {"scenario": scenario, **{k: float(np.mean([s[k] for s in scores])) for k in scores[0]}}
        rows.append(row)
    overall = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "scenario"}
    _print_table(rows, overall)
    pooled = merge_shifts(shifts)
    print("\nwhere frame-exact errors are: boundary shifts against the ground truth, all synthetic demos")
    print(format_shift_table(pooled))
    online = run_online_comparison(demos, seeds)
    return {
        "noise_m": EXAMPLE_NOISE_M,
        "drop_rate": EXAMPLE_DROP_RATE,
        "seeds": seeds,
        "scenarios": rows,
        "mean": overall,
        "boundary_shifts": shift_summary(pooled),
        "online": online,
    }


def run_online_comparison(demos: list, seeds: int) -> dict:
    """The same demos through the online engine (what a policy or robot sees while acting) beside the offline
    one, and the windowed causal baseline: frame-exact GRA per scenario, TSA, plans, latency; then the crowded
    and simultaneous scenarios the same way."""
    from gfvla_reproduce.online_study import format_latency, format_settings, score_settings, settings
    from gfvla_reproduce.synthetic import CROWDED_SCENARIOS, make_demo

    scored = score_settings(demos, settings())
    print("\nonline against offline: frame-exact GRA on the same demos (online = each frame decided from")
    print("the samples up to it; +N = decided N frames later; latency of every transition, frames, + = late)")
    print(format_settings(scored))
    print("\nonline engine (lookahead 0), per transition (signed shift against the ground truth, frames)")
    print(format_latency(scored[1]))
    crowded = [
        make_demo(sc, seed=seed, noise_m=EXAMPLE_NOISE_M, drop_rate=EXAMPLE_DROP_RATE)
        for sc in CROWDED_SCENARIOS
        for seed in range(seeds)
    ]
    crowded_scored = score_settings(crowded, settings())
    print("\ncrowded tables and two hands at once (blocks 6 cm apart), same noise, frame-exact GRA")
    print(format_settings(crowded_scored))
    return {
        "example_set": [s.to_dict() for s in scored],
        "crowded": [s.to_dict() for s in crowded_scored],
    }


def _print_table(rows: list[dict], overall: dict) -> None:
    cols = [
        ("GRA", "gra"),
        ("GRA exact", "gra_exact"),
        ("TSA", "tsa"),
        ("F1@10", "f1_10"),
        ("F1@25", "f1_25"),
        ("F1@50", "f1_50"),
        ("Edit", "edit"),
        ("PC", "pc"),
        ("OA", "oa"),
    ]
    head = f"{'scenario':16s}" + "".join(f"{c:>10s}" for c, _ in cols)
    print(head)
    print("-" * len(head))
    for r in rows + [{"scenario": "mean", **overall}]:
        print(
            f"{r['scenario']:16s}"
            + "".join(f"{r[k]:10.1f}" if k == "edit" else f"{r[k]:10.3f}" for _, k in cols)
        )
