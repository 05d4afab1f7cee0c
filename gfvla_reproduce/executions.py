"""Plans executed in the simulated block world, and the paper's execution figures of a list of runs."""

from __future__ import annotations

import numpy as np

from gfvla_data.metrics import task_success_rate, verification_correctness
from gfvla_data.plan import Plan


def execute_runs(plan: Plan, task: str, seeds: list[int], options) -> list[dict]:
    """`plan` executed in `task`'s block world once per seed (one env for all), each run as a dict."""
    from lerobot_env_gfvla.env import GfvlaBlocksEnv
    from lerobot_env_gfvla.execution import execute_plan

    env = GfvlaBlocksEnv(task, obs_type="agent_pos")
    try:
        return [execute_plan(plan, task, s, options, env=env).to_dict() for s in seeds]
    finally:
        env.close()


def summarize_runs(runs: list[dict]) -> dict:
    """TSR, GSR, PSR (pooled over runs), 6DPE means and the failed nodes of a list of runs."""
    if not runs:
        return {"runs": 0}
    grasps = [r["gsr"] for r in runs if r["gsr"] is not None]
    places = [r["psr"] for r in runs if r["psr"] is not None]
    pos = [p["pos_err_m"] for r in runs for p in r["pose_error_6d"]]
    rot = [p["rot_err_deg"] for r in runs for p in r["pose_error_6d"] if p["rot_err_deg"] is not None]
    checks = [tuple(v) for r in runs for v in r.get("verifications", [])]
    rewards = [r["cross_hand"]["mean_reward"] for r in runs if r["cross_hand"].get("mean_reward") is not None]
    return {
        "runs": len(runs),
        "tsr": task_success_rate([r["success"] for r in runs]),
        "gsr": float(np.mean(grasps)) if grasps else None,
        "psr": float(np.mean(places)) if places else None,
        "pos_err_mm": float(np.mean(pos) * 1000) if pos else None,
        "rot_err_deg": float(np.mean(rot)) if rot else None,
        "vc": verification_correctness([a for a, _ in checks], [b for _, b in checks]) if checks else None,
        "cross_hand_reward": float(np.mean(rewards)) if rewards else None,
        "time_s": float(np.mean([r["time_s"] for r in runs])),
        "failures": [
            {
                "seed": r["seed"],
                "tree": r["tree_status"],
                **(
                    r["failed"]
                    or {
                        "reason": "every node verified, the task's own check failed: "
                        + "; ".join(
                            f"{p['object']} {p['pos_err_m'] * 100:.1f} cm off"
                            for p in r["pose_error_6d"]
                            if not p["ok"]
                        )
                    }
                ),
            }
            for r in runs
            if not r["success"]
        ],
    }
