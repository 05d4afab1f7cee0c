"""Closed-loop evaluation of the scripted expert in the env: success rate, GSR, PSR, 6DPE, TSR (`summarize` is
shared with `evaluate_policy`)."""

from __future__ import annotations

import json

import numpy as np
from tqdm import tqdm

from gfvla_data.errors import GfvlaError
from lerobot_env_gfvla.env import GfvlaBlocksEnv
from lerobot_env_gfvla.expert import ScriptedExpert


def run_expert_episode(env: GfvlaBlocksEnv, seed: int) -> dict:
    env.reset(seed=seed)
    expert = ScriptedExpert(env)
    expert.reset()
    info = {}
    for _ in range(env.layout.max_steps):
        _, _, terminated, _, info = env.step(expert.act())
        if terminated:
            break
    errs = env.tracker.pose_errors()
    return {
        "seed": seed,
        "success": bool(info["is_success"]),
        "steps": env.steps,
        "events": info["events"],
        "pose_error_6d": errs,
    }


def eval_expert(task: str, episodes: int, seed: int = 0, progress: bool = True) -> dict:
    if episodes < 1:
        raise GfvlaError(f"--episodes {episodes}: need at least 1 episode")
    env = GfvlaBlocksEnv(task, obs_type="agent_pos")
    runs = [
        run_expert_episode(env, seed + i)
        for i in tqdm(range(episodes), desc=f"expert {task}", disable=not progress)
    ]
    env.close()
    return summarize(task, env.layout.task.family, runs, seed)


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % by default): unlike the normal approximation it stays
    inside [0, 1] and is not empty at 0 or n successes, which small evaluations hit."""
    if n < 1:
        raise ValueError("an interval needs at least one episode")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def summarize(task: str, family: str, runs: list[dict], seed: int) -> dict:
    """The paper's metrics over episodes (each {seed, success, events, pose_error_6d}): TSR = success rate, GSR =
    successful grasps / grasps, PSR = successful places / places, 6DPE = mean pose errors of the goal blocks."""
    episodes = len(runs)
    grasps = [e for r in runs for e in r["events"] if e["kind"] == "grasp"]
    places = [e for r in runs for e in r["events"] if e["kind"] == "place"]
    pos = [p["pos_err_m"] for r in runs for p in r["pose_error_6d"]]
    rot = [p["rot_err_deg"] for r in runs for p in r["pose_error_6d"] if p["rot_err_deg"] is not None]
    return {
        "task": task,
        "family": family,
        "episodes": episodes,
        "seed0": seed,
        "success_rate": float(np.mean([r["success"] for r in runs])),  # TSR
        "success_ci95": list(wilson_interval(sum(bool(r["success"]) for r in runs), episodes)),
        "gsr": float(np.mean([bool(e["success"]) for e in grasps])) if grasps else None,
        "psr": float(np.mean([bool(e["success"]) for e in places])) if places else None,
        "grasps": len(grasps),
        "places": len(places),
        # the mean is what the paper reports; one block knocked off the table dominates it, the median does not
        "pose_error_6d": {
            "pos_m_mean": float(np.mean(pos)) if pos else None,
            "pos_m_median": float(np.median(pos)) if pos else None,
            "rot_deg_mean": float(np.mean(rot)) if rot else None,
        },
        "failed_seeds": [r["seed"] for r in runs if not r["success"]],
    }


def as_json_line(result: dict) -> str:
    return json.dumps(result, separators=(",", ":"))
