"""`gfvla sim execute-plan` and `gfvla sim imitate`: run plans as behaviour trees in the block world."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path


def _execution_args(q) -> None:
    q.add_argument(
        "--placement",
        choices=["plan", "absolute"],
        default="plan",
        help="plan: relative to the reference block where the plan gives one (default); absolute: "
        "always the recorded table pose",
    )
    q.add_argument(
        "--arm-choice",
        choices=["cross-hand", "plan"],
        default="cross-hand",
        help="cross-hand: the paper's rule picks the arm of each single step (default); plan: the plan's side",
    )
    q.add_argument(
        "--no-verify", action="store_true", help="skip the verify conditions and retries (ablation)"
    )


def _skill_args(q) -> None:
    q.add_argument(
        "--skills",
        choices=["scripted", "policy"],
        default="scripted",
        help="where each node's motion comes from: scripted: the expert's pick and place primitives "
        "(default); policy: a LeRobot policy checkpoint (--policy-path), stepped until the node's "
        "verify condition holds or --node-steps run out",
    )
    q.add_argument(
        "--policy-path",
        "--policy.path",
        dest="policy_path",
        type=Path,
        default=None,
        help="with --skills policy: the checkpoint's pretrained_model folder",
    )
    q.add_argument(
        "--dataset-root",
        type=Path,
        default=None,
        help="with --skills policy: the policy's training dataset; the env's observations follow it",
    )
    q.add_argument("--device", default="cpu", help="with --skills policy: torch device of the policy")
    q.add_argument(
        "--node-steps",
        type=int,
        default=None,
        help="with --skills policy: env steps (5 Hz) a node side gets before it fails (default 60)",
    )


def add_parsers(sub) -> None:
    q = sub.add_parser(
        "execute-plan",
        help="execute a gfvla.plan/1 plan as a behaviour tree; one JSON line",
        description="Build a py_trees behaviour tree from PLAN.json and execute it with the dual-arm "
        "robot in TASK's layout for SEED. Prints one JSON line: success, per-node "
        "outcomes, GSR, PSR, 6DPE, time.",
    )
    q.add_argument("plan", type=Path, help="plan JSON (schema gfvla.plan/1), e.g. from 'gfvla graph --plan'")
    q.add_argument("--task", required=True, help="task name (see 'gfvla sim tasks')")
    q.add_argument("--seed", type=int, default=0, help="layout seed")
    q.add_argument(
        "--video", type=Path, default=None, help="write the top camera as MP4 here (must not exist)"
    )
    _execution_args(q)
    _skill_args(q)
    q = sub.add_parser(
        "imitate",
        help="execute a converted human demo's plan in its own and in new layouts (PTR)",
        description="Read episode N's plan from a dataset written by 'gfvla convert demos', execute "
        "it in the demo's own layout (its recorded seed) and at --seeds; one JSON line.",
    )
    q.add_argument("dataset", type=Path, help="enriched LeRobot dataset root")
    q.add_argument("--episode", type=int, default=0)
    q.add_argument("--task", required=True, help="the task the demo shows (see 'gfvla sim tasks')")
    q.add_argument("--seeds", type=int, nargs="+", default=[], help="new layouts to execute the plan in")
    q.add_argument("--out", type=Path, default=None, help="also write every run's full result as JSON here")
    _execution_args(q)
    _skill_args(q)


def _options(args):
    from lerobot_env_gfvla.execution import ExecutionOptions

    return ExecutionOptions(placement=args.placement, arm_choice=args.arm_choice, verify=not args.no_verify)


def _skills(args):
    """The skill back-end the arguments ask for; options of the policy back-end without it are refused."""
    from gfvla_data.errors import GfvlaError
    from lerobot_env_gfvla.skill_backends import DEFAULT_NODE_STEPS, ScriptedSkills, load_policy_skills

    if args.skills == "scripted":
        given = [
            f"--{n.replace('_', '-')}"
            for n in ("policy_path", "dataset_root", "node_steps")
            if getattr(args, n) is not None
        ]
        if given:
            raise GfvlaError(
                f"{given[0]} applies to --skills policy only; add --skills policy or drop {given[0]}"
            )
        return ScriptedSkills()
    if args.policy_path is None:
        raise GfvlaError(
            "--skills policy needs --policy-path CKPT (a checkpoint's pretrained_model folder, e.g. "
            "outputs/RUN/checkpoints/last/pretrained_model)"
        )
    node_steps = DEFAULT_NODE_STEPS if args.node_steps is None else args.node_steps
    if node_steps < 1:
        raise GfvlaError(f"--node-steps {node_steps}: a policy needs at least 1 env step per node")
    return load_policy_skills(args.policy_path, args.task, args.dataset_root, args.device, node_steps)


def _new_file(path: Path, what: str) -> None:
    from gfvla_data.errors import GfvlaError

    if path.exists():
        raise GfvlaError(f"{what} {path} already exists; remove it or choose another path")
    if not path.parent.is_dir():
        raise GfvlaError(f"{what} {path}: folder {path.parent} does not exist; create it first")


def run(args: argparse.Namespace) -> int:
    from gfvla_data.fileio import read_document
    from gfvla_data.plan import Plan
    from lerobot_env_gfvla.tasks import parse_task

    parse_task(args.task)
    if args.sim_command == "execute-plan":
        from lerobot_env_gfvla.execution import execute_plan

        plan = Plan.from_dict(read_document(args.plan, "json"), where=str(args.plan))
        tmp = None
        if args.video is not None:
            _new_file(args.video, "--video")
        skills = _skills(args)
        if args.video is not None:
            tmp = args.video.with_name(f".{args.video.name}.partial.mp4")
        try:
            res = execute_plan(plan, args.task, args.seed, _options(args), video=tmp, skills=skills)
            if tmp is not None:
                os.replace(tmp, args.video)
        finally:
            if tmp is not None and tmp.exists():
                tmp.unlink()
        print(json.dumps(res.to_dict(), separators=(",", ":")))
        return 0 if res.success else 1
    if args.sim_command == "imitate":
        from lerobot_env_gfvla.imitation import imitate, read_demo_plan

        if args.out is not None:
            _new_file(args.out, "--out")
        demo = read_demo_plan(args.dataset, args.episode)
        result = imitate(demo, args.task, args.seeds, _options(args), skills=_skills(args))
        summary = result.summary()
        if args.out is not None:
            runs = ([result.own_layout] if result.own_layout else []) + result.new_layouts
            tmp = args.out.with_name(f".{args.out.name}.partial")
            tmp.write_text(json.dumps({"summary": summary, "runs": [r.to_dict() for r in runs]}, indent=1))
            os.replace(tmp, args.out)
        print(json.dumps(summary, separators=(",", ":")))
        return 0
    return 2
