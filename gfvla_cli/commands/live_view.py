"""`--view` of `gfvla sim eval-policy`: the env's live watcher (`lerobot_env_gfvla.live_graph`) feeding rerun
recordings (`gfvla_viewer.live`). The command line joins the two, which do not know each other."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gfvla_viewer.live import LiveRecordings, RerunLiveSink


class LiveView:
    """What `lerobot_env_gfvla.cli` calls: `sink(policy)` once the policy is loaded, `close()` at the end of the
    run, `abort()` when it fails (nothing half-written is left)."""

    def __init__(self, target: str, run_name: str):
        self.run_name = run_name
        self.recordings = LiveRecordings(target, application_id=f"gfvla live {run_name}")

    def sink(self, policy) -> RerunLiveSink:
        return RerunLiveSink(self.recordings, f"{getattr(policy.config, 'type', 'policy')} {self.run_name}")

    def close(self) -> None:
        path = self.recordings.close()
        if path is not None:
            print(f"live view: {path} (open it with `rerun {path}`)", file=sys.stderr)

    def abort(self) -> None:
        self.recordings.abort()


def run_name(policy_path: Path) -> str:
    """outputs/RUN/checkpoints/last/pretrained_model -> RUN; another folder: its own name."""
    parts = Path(policy_path).resolve().parts
    if len(parts) >= 4 and parts[-3] == "checkpoints":
        return parts[-4]
    return parts[-1] if parts else "policy"


def attach(args: argparse.Namespace) -> None:
    """Give a `gfvla sim eval-policy` command with `--view` its live view."""
    args.live_view = LiveView(args.view, run_name(args.policy_path))
