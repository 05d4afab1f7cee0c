"""Imitation from one converted human demonstration: read the episode's plan (`gf.plan`) from an enriched LeRobot
dataset and execute it on the robot, in the demo's own layout (its recorded seed) and in new ones (PTR)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq

from gfvla_data.errors import GfvlaError
from gfvla_data.metrics import plan_transferability, task_success_rate
from gfvla_data.plan import Plan
from lerobot_env_gfvla.env import GfvlaBlocksEnv
from lerobot_env_gfvla.execution import ExecutionOptions, PlanRun, execute_plan
from lerobot_env_gfvla.skill_backends import SkillBackend


@dataclass(frozen=True)
class DemoPlan:
    episode: int
    plan: Plan
    task: str | None  # the task the demo was recorded in (provenance metadata), if known
    seed: int | None  # its layout seed, if known
    source: str | None


def read_demo_plans(dataset: str | Path) -> list[DemoPlan]:
    """The plan and recording metadata of every episode of a dataset written by `gfvla convert demos`."""
    root = Path(dataset)
    files = sorted((root / "data").rglob("*.parquet"))
    if not (root / "meta" / "info.json").exists() or not files:
        raise GfvlaError(
            f"{root}: not a LeRobot dataset root (no meta/info.json or data/*.parquet); pass the folder "
            "written by 'gfvla convert demos'"
        )
    out: dict[int, DemoPlan] = {}
    for f in files:
        try:
            t = pq.read_table(f, columns=["episode_index", "gf.plan", "gf.provenance"])
        except (KeyError, ValueError):
            raise GfvlaError(
                f"{f}: has no gf.plan / gf.provenance columns; convert the demos with 'gfvla convert "
                "demos' (a plain LeRobot dataset carries no plan)"
            ) from None
        eps = t.column("episode_index").to_pylist()
        for k, episode in enumerate(eps):
            if episode in out or (k and eps[k - 1] == episode):
                continue
            plan_text, prov_text = t.column("gf.plan")[k].as_py(), t.column("gf.provenance")[k].as_py()
            plan = Plan.from_dict(json.loads(plan_text), where=f"{root} episode {episode} gf.plan")
            prov = json.loads(prov_text) if prov_text else {}
            meta = prov.get("metadata") or {}
            seed = meta.get("seed")
            out[episode] = DemoPlan(
                episode, plan, meta.get("task"), None if seed is None else int(seed), prov.get("source")
            )
    return [out[e] for e in sorted(out)]


def read_demo_plan(dataset: str | Path, episode: int) -> DemoPlan:
    """One episode's plan and recording metadata."""
    plans = read_demo_plans(dataset)
    for d in plans:
        if d.episode == episode:
            return d
    raise GfvlaError(f"{dataset}: no episode {episode}; it holds episodes {[d.episode for d in plans]}")


@dataclass
class Imitation:
    episode: int
    task: str
    demo_seed: int | None
    own_layout: PlanRun | None
    new_layouts: list[PlanRun]

    def summary(self) -> dict:
        new = [r.success for r in self.new_layouts]
        own = None if self.own_layout is None else task_success_rate([self.own_layout.success])
        tr = plan_transferability(new, own) if new else None
        return {
            "episode": self.episode,
            "task": self.task,
            "demo_seed": self.demo_seed,
            "own_layout_success": None if self.own_layout is None else self.own_layout.success,
            "new_layout_seeds": [r.seed for r in self.new_layouts],
            "new_layout_successes": new,
            "ptr": None if tr is None else tr.ptr,
            "ptr_ratio_to_own": None if tr is None else tr.ratio_to_source,
            "failures": [
                {"seed": r.seed, **(r.failed or {"reason": "tree succeeded, the task check did not"})}
                for r in ([self.own_layout] if self.own_layout else []) + self.new_layouts
                if not r.success
            ],
        }


def imitate(
    demo: DemoPlan,
    task: str,
    seeds: list[int],
    options: ExecutionOptions | None = None,
    own_layout: bool = True,
    skills: SkillBackend | None = None,
) -> Imitation:
    """Execute the demo's plan in its own layout (when its seed is known and `own_layout`) and at `seeds`, with the
    nodes' motion from `skills` (default: the scripted primitives; a `PolicySkills` lets a checkpoint act)."""
    if demo.task is not None and demo.task != task:
        raise GfvlaError(
            f"episode {demo.episode} was recorded in task {demo.task!r}, not {task!r}; pass --task "
            f"{demo.task}"
        )
    env = skills.make_env(task) if skills is not None else GfvlaBlocksEnv(task, obs_type="agent_pos")
    try:
        own = None
        if own_layout and demo.seed is not None:
            own = execute_plan(demo.plan, task, demo.seed, options, env=env, skills=skills)
        new = [
            execute_plan(demo.plan, task, s, options, env=env, skills=skills) for s in seeds if s != demo.seed
        ]
    finally:
        env.close()
    return Imitation(demo.episode, task, demo.seed, own, new)
