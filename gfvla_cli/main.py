"""The `gfvla` console entry point: one subcommand per job, `--help` on each.

Subcommands register themselves through `SUBCOMMANDS`: a module exposing `add_parser(subparsers)` that sets
`func=run(args) -> int` on its parser. User errors (`GfvlaError`) print one line and exit 2.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import sys

from gfvla_cli.console import configure_native_logs
from gfvla_data.errors import GfvlaError

# (module, attribute) pairs; each module's add_parser adds one subcommand. Modules are imported lazily so that
# `gfvla --help` stays fast and a subcommand's heavy imports load only when it runs.
SUBCOMMANDS: list[str] = [
    "gfvla_cli.commands.example",
    "gfvla_cli.commands.graph",
    "gfvla_cli.commands.tracks",
    "gfvla_cli.commands.guard_stats",
]
OPTIONAL_SUBCOMMANDS: list[str] = [
    "lerobot_env_gfvla.cli",  # gfvla sim ...
    "gfvla_conversion.cli",  # gfvla convert / validate / enrich
    "gfvla_cli.commands.view",  # gfvla view / plot
    "gfvla_cli.commands.reproduce",  # gfvla reproduce (needs envs/ and conversion/)
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gfvla",
        description="Information-theoretic scene graphs for LeRobot datasets (GF-VLA).",
    )
    parser.add_argument(
        "--version", action="version", version=f"gfvla {__import__('gfvla_data').__version__}"
    )
    parser.add_argument(
        "--verbose",
        action="store_true",
        help="also show the native libraries' own log lines (FFmpeg, x265 encoder statistics)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(name).add_parser(sub)
    for name in OPTIONAL_SUBCOMMANDS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and name.startswith(exc.name):
                continue  # that part of gfvla is not installed
            raise
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None, own_process: bool = False) -> int:
    """Run one `gfvla` command. `own_process`: the process ends after it (the `gfvla` executable), so a
    command may leave the process in a state only it needs (`gfvla convert` imports LeRobot without torchvision)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    args.own_process = own_process
    configure_native_logs(args.verbose)
    try:
        if args.command == "sim" and getattr(args, "view", None) is not None:
            from gfvla_cli.commands.live_view import attach

            attach(args)  # the env's live watcher into rerun: the command line joins the two packages
        return int(args.func(args) or 0)
    except GfvlaError as exc:
        print(f"gfvla {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gfvla {args.command}: interrupted", file=sys.stderr)
        return 130


def console_main() -> int:
    """The `gfvla` command: `main()`, then a quick exit. Once the command is done, the collector's last passes
    at interpreter exit would walk every object that torch's and LeRobot's imports created (0.6 s of a 10 s
    conversion on a 2-core machine) to find cycles that hold nothing left to write (every file is closed by
    then); `gc.freeze()` leaves those objects out of them. Only here, where the process ends next: `main()`
    called from Python keeps the collector as it was."""
    rc = main(own_process=True)
    gc.freeze()
    return rc


if __name__ == "__main__":
    sys.exit(console_main())
