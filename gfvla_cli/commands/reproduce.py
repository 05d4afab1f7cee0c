"""`gfvla reproduce --out DIR [--quick]`: the paper's four experiments re-run in the block world (tables,
JSON, figures). The experiments live in `gfvla_reproduce`; this module only parses arguments and writes the outputs."""

from __future__ import annotations

import argparse
import json
import os
import shutil
from pathlib import Path

from gfvla_data.errors import GfvlaError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reproduce",
        help="re-run the paper's Exp I-IV and ablations in the simulated block world",
        description="Record simulated human demos of the paper's tasks, convert them, score graphs, segments "
        "and "
        "plans against ground truth (Exp I, II), execute each task's demo plan with the dual-arm robot in "
        "its own "
        "and in new layouts (Exp III, IV) with ablations, and write DIR/tables.md, DIR/results.json, "
        "DIR/figures/*.png (the demos and datasets stay under DIR/work/). --quick fits in about 30 minutes "
        "on 2 cores; "
        "--policy-plans adds the GF-VLA policy's generated plans (one lerobot-train run per variant).",
    )
    p.add_argument("--out", type=Path, required=True, help="new output folder (must not exist)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="1 demo per task, 3 new layouts (ablations in 1), no "
        "literal-rules conversion; default (full): 3 demos per task, 10 new layouts (ablations in 3), "
        "literal rules",
    )
    p.add_argument(
        "--perception",
        choices=["exact", "aruco"],
        default="exact",
        help="exact: the recordings' tracks through the tracks back-end (default); aruco: markers in "
        "640x480 RGB-D video (slower)",
    )
    p.add_argument("--new-layouts", type=int, default=None, help="new layouts per task (quick 3, full 10)")
    p.add_argument(
        "--demos-per-task", type=int, default=None, help="demos per task for Exp I/II (quick 1, full 3)"
    )
    p.add_argument("--tasks", nargs="+", default=None, help="a subset of the experiments' tasks")
    p.add_argument(
        "--policy-plans",
        action="store_true",
        help="Exp II also for the GF-VLA policy: train it (lerobot-train, a tiny in-code config) on the "
        "converted demos once per variant (full, no graph, no CoT, single head), generate a plan per demo "
        "with its LLM head, score PC/OA/VC and execute each task's plan like the rule planner's",
    )
    p.add_argument(
        "--policy-steps",
        type=int,
        default=None,
        help="lerobot-train steps per policy variant (quick 200, full 1000; the plan head gets half)",
    )
    p.add_argument(
        "--policy-variants",
        nargs="+",
        default=None,
        help="a subset of the policy variants: gfvla no_graph no_cot single_head",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gfvla_reproduce.study import make_study

    study = make_study(args.quick, args.perception, args.new_layouts, args.tasks, args.demos_per_task)
    policy = None
    if args.policy_plans or args.policy_steps is not None or args.policy_variants:
        from gfvla_reproduce.policy_training import policy_training

        if not args.policy_plans:
            raise GfvlaError("--policy-steps / --policy-variants need --policy-plans")
        policy = policy_training(args.quick, args.policy_steps, args.policy_variants)
    out: Path = args.out
    if out.exists():
        raise GfvlaError(f"--out {out} already exists; remove it or choose a new folder")
    if not out.parent.is_dir():
        raise GfvlaError(f"--out {out}: folder {out.parent} does not exist; create it first")
    partial = out.with_name(f".{out.name}.partial")
    if partial.exists():
        shutil.rmtree(partial)  # an interrupted earlier run: start again
    from gfvla_reproduce.figures import execution_figure, exp1_figure
    from gfvla_reproduce.run import reproduce
    from gfvla_reproduce.tables import report

    try:
        partial.mkdir()
        results = reproduce(study, partial / "work", policy)
        (partial / "results.json").write_text(json.dumps(results, indent=1))
        text = report(results)
        (partial / "tables.md").write_text(text)
        (partial / "figures").mkdir()
        exp1_figure(results, partial / "figures" / "exp1_accuracy.png")
        execution_figure(results, partial / "figures" / "exp3_exp4_tsr.png")
        os.replace(partial, out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)  # nothing half-written
        raise
    print(text)
    print(f"written: {out}/tables.md, {out}/results.json, {out}/figures/")
    return 0
