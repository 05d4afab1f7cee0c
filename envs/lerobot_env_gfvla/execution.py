"""Execute a plan in the block world: build its behaviour tree, tick it once per 5 Hz env step, score the episode.

The result holds the task's own success check (TSR), the per-node outcomes, GSR / PSR from the env's grasp and
place events, the 6-D pose errors, the simulated time, and the cross-hand decisions with their human-concordance reward.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from py_trees.common import Status

from gfvla_data.crosshand import agreement_rate
from gfvla_data.errors import GfvlaError
from gfvla_data.plan import Plan
from lerobot_env_gfvla.behavior import Execution, build_tree
from lerobot_env_gfvla.env import GfvlaBlocksEnv
from lerobot_env_gfvla.expert import HOME
from lerobot_env_gfvla.scene import ARMS
from lerobot_env_gfvla.skill_backends import ScriptedSkills, SkillBackend
from lerobot_env_gfvla.skills import ArmCommands, move

SETTLE_S = 1.0  # after the tree ends: time for the task's hold check (plus hold_s) before judging it
RETREAT_M = 0.06  # how far a back-end with retreat_after lifts the open grippers once the tree succeeds


@dataclass
class ExecutionOptions:
    placement: str = "plan"  # plan (relative where given) | absolute
    arm_choice: str = "cross-hand"  # cross-hand | plan
    verify: bool = True  # False: no verify conditions, no retries (ablation)
    max_steps: int | None = None  # env steps; default twice the task's limit (room for retries)


@dataclass
class PlanRun:
    task: str
    seed: int
    success: bool
    tree_status: str
    failed: dict | None  # the first failed node: step, node, side, object, arm, reason
    nodes: list[dict]
    gsr: float | None
    psr: float | None
    pose_error_6d: list[dict]
    time_s: float
    steps: int
    both_arms_moving_steps: int  # env steps in which both arms' commands changed
    cross_hand: dict = field(default_factory=dict)
    verifications: list[list[bool]] = field(
        default_factory=list
    )  # [verify said placed, task slot check] per check
    skills: dict = field(default_factory=dict)  # the skill back-end that drove the nodes

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _rate(events: list[dict], kind: str) -> float | None:
    ev = [e for e in events if e["kind"] == kind]
    return float(np.mean([bool(e["success"]) for e in ev])) if ev else None


def execute_plan(
    plan: Plan,
    task: str,
    seed: int,
    options: ExecutionOptions | None = None,
    video: Path | None = None,
    video_size: tuple[int, int] = (320, 240),
    env: GfvlaBlocksEnv | None = None,
    skills: SkillBackend | None = None,
) -> PlanRun:
    """Run `plan` in `task`'s layout for `seed` with the nodes' motion from `skills` (default: the scripted
    primitives); pass `env` (one the back-end's `make_env` gives) to reuse one across seeds."""
    opts = options or ExecutionOptions()
    skills = skills or ScriptedSkills()
    own_env = env is None
    env = env or skills.make_env(task)
    if env.task != task:
        raise GfvlaError(f"the env runs task {env.task!r}, the plan is to run in {task!r}")
    writer = renderer = None
    try:
        obs, _ = env.reset(seed=seed)
        w = env.world
        ex = Execution(
            w, env.layout.task, ArmCommands(w), env.control_dt, opts.placement, opts.arm_choice, skills=skills
        )
        tree = build_tree(plan, ex, verify=opts.verify)
        if video is not None:
            from gfvla_dataset.video_writer import H264Writer
            from lerobot_env_gfvla.rendering import SceneRenderer

            renderer = SceneRenderer(w.model, *video_size)
            writer = H264Writer(Path(video), *video_size, fps=round(1 / env.control_dt))
        limit = opts.max_steps or 2 * env.layout.max_steps
        info: dict = {}
        # Both arms to their carrying-height home first, as the expert does: from the start pose (14 cm above
        # the table, beside the front row) an idle arm stands in the way of the other reaching a block near it.
        homing = [move(ex.cmds, a, HOME[a], 0.0, 1.0, duration=0.6, dt=env.control_dt) for a in ARMS]
        for _ in zip(*homing) if skills.home_first else ():
            obs, _, _, _, info = env.step(ex.cmds.action())
            if writer is not None:
                writer.write(renderer.render(w.data, "top")[0])
        skills.begin(env, obs)
        both = 0
        retreat: list = []
        t0 = w.time
        status = Status.RUNNING
        settle = int(np.ceil((env.layout.task.hold_s + SETTLE_S) / env.control_dt))
        while env.steps < limit:
            if status == Status.RUNNING:
                ex.moving = {}
                tree.tick_once()
                status = tree.status
                both += all(ex.moving.get(a, False) for a in ARMS)
                if status == Status.FAILURE:
                    break
                if status == Status.SUCCESS:
                    limit = min(limit, env.steps + settle)
                    if skills.retreat_after:
                        retreat = [
                            move(
                                ex.cmds,
                                a,
                                np.asarray(ex.cmds.cmd[a][:3], float) + [0.0, 0.0, RETREAT_M],
                                None,
                                1.0,
                                duration=0.6,
                                dt=env.control_dt,
                            )
                            for a in ARMS
                        ]
            for step in retreat:
                next(step, None)
            obs, _, terminated, _, info = env.step(ex.cmds.action())
            skills.observe(obs)
            if writer is not None:
                writer.write(renderer.render(w.data, "top")[0])
            if terminated and status == Status.SUCCESS:
                break
        timed_out = status == Status.RUNNING
        if timed_out:
            for o in ex.outcomes:
                if o.status == "running":
                    o.status, o.reason = (
                        "failure",
                        f"timed out after {env.steps} env steps ({env.steps * env.control_dt:.0f} s)",
                    )
        failed = next((o.to_dict() for o in ex.outcomes if o.status == "failure"), None)
        events = info.get("events", [])
        rewards = [d.reward for d in ex.decisions if d.reward is not None]
        return PlanRun(
            task=task,
            seed=seed,
            success=bool(info.get("is_success", False)),
            tree_status="timeout" if timed_out else status.name.lower(),
            failed=failed,
            nodes=[o.to_dict() for o in ex.outcomes],
            gsr=_rate(events, "grasp"),
            psr=_rate(events, "place"),
            pose_error_6d=env.tracker.pose_errors(),
            time_s=round(w.time - t0, 3),
            steps=env.steps,
            both_arms_moving_steps=int(both),
            verifications=[list(v) for v in ex.verifications],
            skills=skills.describe(),
            cross_hand={
                "arm_choice": opts.arm_choice,
                "decisions": len(ex.decisions),
                "agreement_with_plan": agreement_rate(ex.decisions),
                "human_concordance_reward": float(np.sum(rewards)) if rewards else None,
                "mean_reward": float(np.mean(rewards)) if rewards else None,
            },
        )
    finally:
        if writer is not None:
            writer.close()
        if renderer is not None:
            renderer.close()
        if own_env:
            env.close()
