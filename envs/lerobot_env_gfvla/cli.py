"""`gfvla sim ...`: record demonstrations and robot trials, evaluate the scripted expert, list tasks, execute
plans. Loaded by gfvla_cli.main through `add_parser(subparsers)`; heavy imports happen inside `run`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sim",
        help="simulated dual-arm block world: record demos/trials, evaluate the expert",
        description="Simulated dual-arm block world (MuJoCo): raw recordings with ground truth.",
    )
    sub = p.add_subparsers(dest="sim_command", metavar="SIM_COMMAND", required=True)

    def common(q, episodes_default=1):
        q.add_argument(
            "--task",
            required=True,
            help="task name, e.g. letter_L or tower_square+distractor (see 'gfvla sim tasks')",
        )
        q.add_argument(
            "--episodes", type=int, default=episodes_default, help="number of episodes (seeds seed..seed+N-1)"
        )
        q.add_argument("--seed", type=int, default=0, help="first seed")

    q = sub.add_parser(
        "record-demos", help="human demonstration folders (RGB MP4, depth PNG, calibration, ground truth)"
    )
    common(q)
    q.add_argument("--out", required=True, type=Path, help="new output directory (must not exist)")
    q.add_argument("--width", type=int, default=640)
    q.add_argument("--height", type=int, default=480)
    q.add_argument("--fps", type=int, default=30)
    q.add_argument("--no-depth", action="store_true", help="skip the top camera's depth PNGs")
    q.add_argument("--shadows", action="store_true", help="render shadows (about 3x slower on a CPU)")
    q = sub.add_parser("record-trials", help="dual-arm robot trials, one ROS 2 MCAP per trial")
    common(q)
    q.add_argument("--out", required=True, type=Path, help="new output directory (must not exist)")
    q.add_argument("--width", type=int, default=640)
    q.add_argument("--height", type=int, default=480)
    q.add_argument("--shadows", action="store_true", help="render shadows (about 3x slower on a CPU)")
    q = sub.add_parser("eval-expert", help="success rate of the scripted expert, as one JSON line")
    common(q, episodes_default=20)
    q = sub.add_parser(
        "eval-policy",
        help="TSR, GSR, PSR and 6DPE of a trained LeRobot policy (table + JSON)",
        description="Rolls a LeRobot policy checkpoint out in the block world with LeRobot's own "
        "make_env / make_policy / processors / rollout, one episode per seed, and reports "
        "the paper's metrics from the env's grasp and place events.",
    )
    q.add_argument(
        "--policy.path",
        "--policy-path",
        dest="policy_path",
        required=True,
        type=Path,
        help="the checkpoint's pretrained_model folder",
    )
    common(q, episodes_default=10)
    q.set_defaults(seed=1000)
    q.add_argument(
        "--dataset-root",
        "--env.dataset_root",
        dest="dataset_root",
        type=Path,
        default=None,
        help="the policy's training dataset: the env's cameras, sizes and observations follow it",
    )
    q.add_argument("--device", default="cpu", help="torch device of the policy (cpu, cuda, mps)")
    q.add_argument(
        "--episode-length", type=int, default=None, help="env steps per episode (default: the task's)"
    )
    q.add_argument(
        "--out", type=Path, default=None, help="write the metrics and per-episode runs as JSON here"
    )
    q.add_argument(
        "--view",
        default=None,
        metavar="spawn|serve|FILE.rrd",
        help="watch the episodes while they run in rerun: each 30 Hz sample's online scene graph (the policy's "
        "own observation where it reads one), the commands, grasps and places, the generated plan; one "
        "recording per episode. spawn: a local viewer; serve: gRPC + web viewer (kept serving at the end "
        "until Ctrl-C); FILE.rrd: written when the run ends",
    )
    sub.add_parser("tasks", help="list task names, families and instructions")
    from lerobot_env_gfvla import plan_cli

    plan_cli.add_parsers(sub)  # execute-plan, imitate
    p.set_defaults(func=run)


def _size(args) -> None:
    from gfvla_data.errors import GfvlaError

    if not (16 <= args.width <= 1920 and 16 <= args.height <= 1080):
        raise GfvlaError(
            f"--width {args.width} --height {args.height}: use a size between 16x16 and 1920x1080"
        )


def run(args: argparse.Namespace) -> int:
    from gfvla_data.errors import GfvlaError

    if args.sim_command == "tasks":
        from lerobot_env_gfvla.tasks import TASKS, VARIATIONS

        for name, t in TASKS.items():
            print(f"{name:24s} {t.family:22s} {t.instruction}")
        print(f"variations: append +{' / +'.join(VARIATIONS)}")
        return 0
    if args.sim_command in ("execute-plan", "imitate"):
        from lerobot_env_gfvla import plan_cli, require_mujoco

        require_mujoco()
        return plan_cli.run(args)
    if args.episodes < 1:
        raise GfvlaError(f"--episodes {args.episodes}: need at least 1 episode")
    from lerobot_env_gfvla import require_mujoco

    require_mujoco()
    if args.sim_command == "record-demos":
        _size(args)
        if args.fps < 1 or args.fps > 120:
            raise GfvlaError(f"--fps {args.fps}: use 1..120")
        from lerobot_env_gfvla.record_demos import record_demos

        stats = record_demos(
            args.task,
            args.episodes,
            args.out,
            seed=args.seed,
            width=args.width,
            height=args.height,
            fps=args.fps,
            depth=not args.no_depth,
            shadows=args.shadows,
        )
        print(
            json.dumps({"out": str(args.out), "demos": len(stats), "frames": sum(s["frames"] for s in stats)})
        )
        return 0
    if args.sim_command == "record-trials":
        _size(args)
        from lerobot_env_gfvla.record_trials import record_trials

        res = record_trials(
            args.task,
            args.episodes,
            args.out,
            seed=args.seed,
            width=args.width,
            height=args.height,
            shadows=args.shadows,
        )
        print(
            json.dumps(
                {"out": str(args.out), "trials": len(res), "successes": sum(r["success"] for r in res)}
            )
        )
        return 0
    if args.sim_command == "eval-policy":
        from lerobot_env_gfvla.evaluate_policy import PolicyEvalOptions, eval_policy, table, write_json

        if args.out is not None and args.out.exists():
            raise GfvlaError(f"{args.out}: already exists; choose a new --out")
        live = getattr(args, "live_view", None)  # set by the gfvla command (gfvla_cli) from --view
        if args.view is not None and live is None:
            raise GfvlaError("--view needs gfvla's viewer: run it as `gfvla sim eval-policy ... --view ...`")
        try:
            result = eval_policy(
                PolicyEvalOptions(
                    args.policy_path,
                    args.task,
                    args.episodes,
                    args.seed,
                    args.dataset_root,
                    args.device,
                    args.episode_length,
                    progress=sys.stderr.isatty(),
                    live_sink=live.sink if live is not None else None,
                )
            )
        except BaseException:
            if live is not None:
                live.abort()
            raise
        print(table(result))
        if args.out is not None:
            write_json(result, args.out)
        if live is not None:
            live.close()  # a file is written now; serve keeps serving until Ctrl-C
        return 0
    if args.sim_command == "eval-expert":
        from lerobot_env_gfvla.evaluate import as_json_line, eval_expert

        print(
            as_json_line(eval_expert(args.task, args.episodes, seed=args.seed, progress=sys.stderr.isatty()))
        )
        return 0
    raise GfvlaError(f"unknown sim command {args.sim_command!r}")
