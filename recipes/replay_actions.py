"""Open-loop replay of a converted dataset's actions in the block world, one dataset frame per env step: what
a policy that imitated the dataset perfectly would do when `lerobot-eval` calls it once per 5 Hz step.

    .venv/bin/python recipes/replay_actions.py DATASET [--task single_hand_move] [--limit STEPS] [--stride N]

Each episode is replayed from its own seed (gf.provenance metadata) within the task's step limit (or --limit);
prints one JSON line: episodes, successes, and the mean fraction of the episode's frames played before the
limit. A dataset at the control rate (--fps 5) reproduces the expert's success; a 30 fps one plays 6x slow and
runs out of steps, unless every 6th frame is played (`--stride 6`, what GF-VLA's action_stride does).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from lerobot_env_gfvla.env import GfvlaBlocksEnv
from lerobot_env_gfvla.tasks import make_layout


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--task", default="single_hand_move")
    ap.add_argument(
        "--limit", type=int, default=None, help="env steps per episode (default: the task's limit)"
    )
    ap.add_argument("--stride", type=int, default=1, help="dataset frames per env step (default 1)")
    a = ap.parse_args()
    fps = json.loads((a.dataset / "meta" / "info.json").read_text())["fps"]
    frames = pq.read_table(
        sorted((a.dataset / "data").rglob("*.parquet")), columns=["episode_index", "action", "gf.provenance"]
    ).to_pandas()
    limit = a.limit or make_layout(a.task, 0).max_steps
    env = GfvlaBlocksEnv(a.task, obs_type="agent_pos")
    wins, played = [], []
    for _ep, f in frames.groupby("episode_index"):
        seed = json.loads(f["gf.provenance"].iloc[0])["metadata"]["seed"]
        actions = np.stack(f["action"].to_numpy())[:: a.stride]
        env.reset(seed=seed)
        ok = False
        for k in range(min(limit, len(actions))):
            _, _, terminated, _, info = env.step(actions[k])
            if terminated:
                ok = bool(info["is_success"])
                break
        wins.append(ok)
        played.append(min(k + 1, len(actions)) / len(actions))
    env.close()
    print(
        json.dumps(
            {
                "dataset": str(a.dataset),
                "fps": fps,
                "stride": a.stride,
                "step_limit": limit,
                "episodes": len(wins),
                "successes": int(sum(wins)),
                "mean_fraction_of_demo_played": round(float(np.mean(played)), 3),
            }
        )
    )


if __name__ == "__main__":
    main()
