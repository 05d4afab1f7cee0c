"""One reproduction run: record demos, convert them, score them (Exp I, II), execute their plans (Exp III, IV)
and the ablations; returns everything as one JSON-ready dict (`results.json`)."""

from __future__ import annotations

import shutil
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

from gfvla_data.metrics import plan_transferability, task_success_rate
from gfvla_data.plan import Plan, PlanStep
from gfvla_reproduce.executions import execute_runs, summarize_runs
from gfvla_reproduce.policy_training import PolicyTraining
from gfvla_reproduce.study import Study

REPO = Path(__file__).resolve().parents[1]
LITERAL_RECIPE = REPO / "recipes" / "engine_paper_literal.yaml"


def _log(msg: str) -> None:
    print(f"[reproduce] {msg}", file=sys.stderr, flush=True)


@dataclass(frozen=True)
class Demo:
    task: str
    seed: int
    folder: Path


def record(study: Study, out: Path) -> list[Demo]:
    from lerobot_env_gfvla.record_demos import record_demos

    demos = []
    out.mkdir(parents=True)
    for i, task in enumerate(study.tasks):
        seed = study.demo_seed0 + 10 * i
        folder = out / task
        record_demos(
            task,
            study.demos_per_task,
            folder,
            seed=seed,
            width=study.width,
            height=study.height,
            depth=study.perception == "aruco",
            progress=False,
        )
        for k in range(study.demos_per_task):
            d = folder / f"demo_{k:06d}"
            if study.perception == "exact":  # the recording's exact tracks stand in for a tracker's output
                shutil.copy(d / "ground_truth" / "tracks.parquet", d / "tracks.parquet")
            demos.append(Demo(task, seed + k, d))
    return demos


def convert(demos: list[Demo], out: Path, study: Study, config: Path | None = None) -> Path:
    from gfvla_conversion.run.convert import ConvertOptions
    from gfvla_conversion.run.convert import convert as run_convert

    backend = "tracks" if study.perception == "exact" else "aruco"
    summary = run_convert(
        ConvertOptions(
            kind="demos",
            sources=[d.folder for d in demos],
            out=out,
            backend=backend,
            config=config,
            on_error="fail",
            progress=False,
        )
    )
    return summary.out


def score(dataset: Path) -> list[dict]:
    """Exp I / II per episode: GRA (lenient and exact), TSA, PC, OA, with the episode's task and seed."""
    from gfvla_conversion.check.quality import score_dataset
    from lerobot_env_gfvla.imitation import read_demo_plans

    demos = {d.episode: d for d in read_demo_plans(dataset)}
    return [
        {"task": demos[q.episode_index].task, "seed": demos[q.episode_index].seed, **q.to_dict()}
        for q in score_dataset(dataset)
    ]


def object_list_plan(plan: Plan) -> Plan:
    """The 'no graph' ablation: what a planner knows from the instruction and the object list alone — one pick
    and place per object in the list's (alphabetical) order, at the recorded table poses, with no relation to
    any other block (order and relations are what the scene graph adds)."""
    pairs: dict[str, tuple[str, dict]] = {}
    for s in plan.steps:
        if s.node != "PlaceObjDual":
            continue
        for side in ("left", "right"):
            v = s.param.get(side)
            if v is not None:
                pairs[v["object"]] = (
                    side,
                    {k: val for k, val in v.items() if k != "relative"} | {"target": None},
                )
    steps = []
    for obj in sorted(pairs):
        side, value = pairs[obj]
        other = "right" if side == "left" else "left"
        steps.append(
            PlanStep("PickObjDual", {side: obj, other: None}, "in the object list", f"{obj} is held")
        )
        steps.append(
            PlanStep("PlaceObjDual", {side: value, other: None}, "its recorded pose", f"{obj} is placed")
        )
    return Plan(plan.task, steps, "object list only")


def execute_demos(dataset: Path, study: Study) -> dict:
    """Exp III / IV: each task's first demo's plan in its own layout and in `new_layouts` new ones, plus the
    ablations in the new layouts. Keyed by task."""
    from lerobot_env_gfvla.execution import ExecutionOptions
    from lerobot_env_gfvla.imitation import read_demo_plans

    first = {}
    for d in read_demo_plans(dataset):  # the first episode of every task
        first.setdefault(d.task, d)
    out = {}
    new = [study.layout_seed0 + j for j in range(study.new_layouts)]
    for task in study.tasks:
        if task not in first:
            continue
        t0 = time.perf_counter()
        demo = first[task]
        full = ExecutionOptions()
        own = execute_runs(demo.plan, task, [demo.seed], full)
        fresh = execute_runs(demo.plan, task, new, full)
        entry = {
            "episode": demo.episode,
            "demo_seed": demo.seed,
            "new_seeds": new,
            "own": summarize_runs(own),
            "new": summarize_runs(fresh),
            "runs": own + fresh,
        }
        tr = plan_transferability(
            [r["success"] for r in fresh], task_success_rate([r["success"] for r in own])
        )
        entry["ptr"], entry["ptr_ratio"] = tr.ptr, tr.ratio_to_source
        few = new[: study.ablation_layouts]
        if study.ablations and few:
            entry["ablations"] = {
                "no_verify": summarize_runs(execute_runs(demo.plan, task, few, replace(full, verify=False))),
                "no_graph": summarize_runs(execute_runs(object_list_plan(demo.plan), task, few, full)),
                "absolute_only": summarize_runs(
                    execute_runs(demo.plan, task, few, replace(full, placement="absolute"))
                ),
                "plan_arms": summarize_runs(
                    execute_runs(demo.plan, task, few, replace(full, arm_choice="plan"))
                ),
            }
        out[task] = entry
        _log(
            f"{task}: own layout {'ok' if own[0]['success'] else 'FAILED'}, new layouts TSR "
            f"{entry['new'].get('tsr')} ({time.perf_counter() - t0:.0f} s)"
        )
    return out


def execute_literal(dataset: Path, study: Study) -> dict:
    """Plans from the literal-rules conversion, executed in the new layouts (TSR only)."""
    from lerobot_env_gfvla.execution import ExecutionOptions
    from lerobot_env_gfvla.imitation import read_demo_plans

    out: dict[str, dict] = {}
    new = [study.layout_seed0 + j for j in range(study.new_layouts)]
    for d in read_demo_plans(dataset):
        if d.task not in out and new:
            out[d.task] = summarize_runs(execute_runs(d.plan, d.task, new, ExecutionOptions()))
    return out


def reproduce(study: Study, work: Path, policy: PolicyTraining | None = None) -> dict:
    """Everything under `work` (demos/, datasets/, policy/); returns the results. With `policy`, Exp II also
    scores and executes the plans of the GF-VLA policy trained on the demos, and of each of its ablation switches."""
    t_start = time.perf_counter()
    timings = {}
    t = time.perf_counter()
    _log(
        f"recording {study.demos_per_task} demo(s) for each of {len(study.tasks)} tasks "
        f"({study.width}x{study.height})"
    )
    demos = record(study, work / "demos")
    timings["record_s"] = time.perf_counter() - t
    t = time.perf_counter()
    _log(f"converting {len(demos)} demos ({study.perception} perception)")
    dataset = convert(demos, work / "datasets" / "demos", study)
    timings["convert_s"] = time.perf_counter() - t
    t = time.perf_counter()
    scores = score(dataset)
    timings["score_s"] = time.perf_counter() - t
    t = time.perf_counter()
    _log(
        f"executing plans: own layout + {study.new_layouts} new layouts per task"
        + (", with ablations" if study.ablations else "")
    )
    executions = execute_demos(dataset, study)
    timings["execute_s"] = time.perf_counter() - t
    literal = None
    if study.literal_engine:
        t = time.perf_counter()
        _log("converting again with the paper's literal engine rules")
        lit = convert(demos, work / "datasets" / "demos_literal", study, config=LITERAL_RECIPE)
        literal = {"scores": score(lit), "executions": execute_literal(lit, study)}
        timings["literal_s"] = time.perf_counter() - t
    policy_plans = None
    if policy is not None:
        from gfvla_reproduce.policy_plans import evaluate_policy_plans

        t = time.perf_counter()
        policy_plans = evaluate_policy_plans(dataset, study, executions, policy, work / "policy")
        timings["policy_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_start
    return {
        "schema": "gfvla.reproduce/1",
        "study": study.to_dict(),
        "scores": scores,
        "executions": executions,
        "literal": literal,
        "policy_plans": policy_plans,
        "timings": {k: round(v, 1) for k, v in timings.items()},
    }
