"""`gfvla push DATASET --repo-id user/name` (registered by gfvla_conversion.cli)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

PUSH_HELP = """\
Publish a LeRobot v3.0 dataset on the Hugging Face Hub the way LeRobot does (LeRobotDataset.push_to_hub: one
upload of the folder, videos included, a dataset card, the v3.0 tag), after checking it with the validator
(any error refuses the push). The card is LeRobot's with gfvla's description: every gfvla column with its units
and meaning, the graph encoding's layout for this roster, the engine configuration and thresholds, perception
back-ends and detection rates, per-episode provenance, the tasks, how to load and view the dataset, and the
GF-VLA paper's citation; tags: LeRobot, gfvla and yours. Log in first with 'hf auth login' (or set HF_TOKEN).
Others then open it by its repo id: LeRobotDataset("user/name"), lerobot-train --dataset.repo_id=user/name,
gfvla view user/name.
"""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "push",
        help="publish a dataset on the Hugging Face Hub with a gfvla dataset card",
        description=PUSH_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("dataset", type=Path, help="dataset root (the folder holding meta/info.json)")
    p.add_argument("--repo-id", required=True, help="<user or org>/<name> on the Hub")
    p.add_argument(
        "--private",
        action="store_true",
        help="create the repo private (an existing repo keeps its visibility)",
    )
    p.add_argument("--branch", default=None, help="push to this branch (created if missing) instead of main")
    p.add_argument(
        "--tags", nargs="+", default=[], metavar="TAG", help="more card tags (gfvla's are always set)"
    )
    p.add_argument("--license", default="apache-2.0", help="license id for the card (default apache-2.0)")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="validate and print the dataset card (README.md) that would be pushed, without contacting "
        "the Hub",
    )
    p.set_defaults(func=run_push)


def run_push(args: argparse.Namespace) -> int:
    from gfvla_conversion.hub.hub import (
        PushRefused,
        PushRequest,
        check_repo_id,
        push_dataset,
        validate_for_push,
    )

    req = PushRequest(
        root=args.dataset,
        repo_id=args.repo_id,
        private=True if args.private else None,
        branch=args.branch,
        tags=tuple(args.tags),
        license=args.license,
    )
    try:
        if args.dry_run:
            from gfvla_conversion.hub.dataset_card import build_card

            check_repo_id(args.repo_id)
            validate_for_push(args.dataset)
            print(build_card(args.dataset, args.repo_id, tags=req.tags, license=req.license))
            print(f"{args.dataset}: valid; not pushed (--dry-run)", file=sys.stderr)
            return 0
        res = push_dataset(req)
    except PushRefused as exc:
        for f in exc.findings:
            print(f, file=sys.stderr)
        raise
    verb = "created" if res.created else "updated"
    print(
        f"{args.dataset}: pushed to {res.repo_id} ({verb}; {res.files} files, revision {res.revision} = "
        "commit "
        f"{res.commit}, tag v3.0) -> {res.url}",
        file=sys.stderr,
    )
    return 0
