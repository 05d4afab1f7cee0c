"""`gfvla` subcommands of the converters' side: `convert`, `enrich`, `validate`, `restore-meta`, `score`, `push`.

`gfvla_cli.main` imports this module and calls `add_parser(subparsers)`; each subcommand sets `func=run(args)->int`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gfvla_conversion.hub.dataset_source import resolve_dataset
from gfvla_data.errors import GfvlaError


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    from gfvla_conversion import commands  # convert demos|trials, enrich

    commands.add_parser(subparsers)
    add_score_parser(subparsers)
    from gfvla_conversion import push_command  # push (Hugging Face Hub)

    push_command.add_parser(subparsers)
    p = subparsers.add_parser(
        "validate",
        help="check a LeRobot dataset (and its gfvla columns); exit 1 with a list of findings",
        description="Check everything LeRobot's loader assumes of a v3.0 dataset (metadata totals, parquet "
        "files, "
        "video spans, timestamps, language rows) plus the gfvla columns (scene-graph JSON, shapes, plan, "
        "provenance). Prints one finding per line; exits 1 when any is an error.",
    )
    p.add_argument(
        "dataset",
        type=Path,
        help="dataset root (the folder holding meta/info.json), or a Hub repo id user/name[@revision]",
    )
    p.add_argument("--no-videos", action="store_true", help="skip opening the video files")
    p.add_argument(
        "--deep",
        action="store_true",
        help="decode every video frame (default: the first and last frame of each episode's span)",
    )
    p.add_argument("--quiet", action="store_true", help="print errors only")
    p.set_defaults(func=run_validate)

    p = subparsers.add_parser(
        "restore-meta",
        help="re-apply the gfvla episode columns of meta/episodes (after delete_episodes/split)",
        description="lerobot-edit-dataset delete_episodes and split drop custom meta/episodes columns. This "
        "re-derives them (gf.plan, gf.success, gf.source ...) from the per-frame gf.* columns, in place.",
    )
    p.add_argument("dataset", type=Path, help="dataset root (the folder holding meta/info.json)")
    p.set_defaults(func=run_restore_meta)


def add_score_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "score",
        help="score a converted demo dataset against its sources' ground truth (GRA, TSA, PC, OA, errors)",
        description="For datasets converted from recordings that carry ground_truth/ (e.g. 'gfvla sim "
        "record-demos'): "
        "per episode the detection rate and median position error of the perceived poses, GRA (0.5 s "
        "tolerance, and frame-exact) of the stored scene graphs, TSA of the stored subtasks, PC/OA of the "
        "stored plan. Prints a table; --json writes the rows.",
    )
    p.add_argument(
        "dataset",
        type=Path,
        help="dataset root (the folder holding meta/info.json), or a Hub repo id user/name[@revision]",
    )
    p.add_argument("--json", type=Path, help="also write the rows as JSON here")
    p.set_defaults(func=run_score)


def run_score(args: argparse.Namespace) -> int:
    import json

    from gfvla_conversion.check.quality import print_table, score_dataset

    source = resolve_dataset(args.dataset)
    rows = score_dataset(source.root)
    print_table(rows)
    if args.json:
        args.json.write_text(
            json.dumps([{**r.to_dict(), "dataset": source.to_dict()} for r in rows], indent=2)
        )
    return 0


def run_validate(args: argparse.Namespace) -> int:
    from gfvla_conversion.check.validate import has_errors, validate_dataset

    findings = validate_dataset(
        resolve_dataset(args.dataset).root, check_videos=not args.no_videos, deep=args.deep
    )
    for f in findings:
        if f.severity == "error" or not args.quiet:
            print(f, file=sys.stdout)
    errors = sum(f.severity == "error" for f in findings)
    warnings = len(findings) - errors
    print(
        f"{args.dataset}: {'INVALID' if errors else 'OK'} ({errors} error(s), {warnings} warning(s))",
        file=sys.stderr,
    )
    return 1 if has_errors(findings) else 0


def run_restore_meta(args: argparse.Namespace) -> int:
    from gfvla_conversion.common import schema as S
    from gfvla_conversion.write.dataset_meta import restore_episode_columns

    root: Path = args.dataset
    info = root / "meta" / "info.json"
    if not info.exists():
        raise GfvlaError(f"{root}: no meta/info.json; pass the root of a LeRobot dataset")
    import json

    feats = json.loads(info.read_text()).get("features", {})
    missing = [k for k in S.GF_EPISODE_CONSTANT if k not in feats]
    if missing:
        raise GfvlaError(
            f"{root}: lacks the per-frame columns {missing}; only datasets written by gfvla can be restored"
        )
    n = restore_episode_columns(root)
    print(f"{root}: gfvla episode columns written for {n} episode(s)", file=sys.stderr)
    return 0
