"""`gfvla reproduce --policy-plans`: GF-VLA trained with lerobot-train on converted demos, its generated plans
parsed (failures counted, never hidden), scored with PC/OA like the rule planner's, executed in the rule
planner's layouts, and one trained model per ablation switch whose checkpoint carries the switch."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import one_line_error

from fixtures.demos import converted_demo
from gfvla_data.errors import GfvlaError
from gfvla_data.plan import Plan, PlanStep

TASK, SEED = "shape_cube", 3
TRUTH_PLAN = Plan(
    TASK,
    [
        PlanStep("PickObjDual", {"left": None, "right": "red_cube"}, "", ""),
        PlanStep(
            "PlaceObjDual",
            {
                "left": None,
                "right": {"object": "red_cube", "target": None, "pose": [0.1, 0.1, 0.025, 0, 0, 0]},
            },
            "",
            "",
        ),
    ],
    "",
)


def test_a_generated_plan_is_scored_like_the_rule_planners_and_a_broken_one_is_counted():
    from gfvla_reproduce.policy_plans import GeneratedPlan, _summary_of, score_generated
    from lerobot_policy_gfvla.plan_targets import plan_target_text

    truth = TRUTH_PLAN.step_keys()
    good = plan_target_text(TRUTH_PLAN.to_dict(), "core")
    plan, err, pc, oa = score_generated(good, truth)
    assert err is None and (pc, oa) == (1.0, 1.0) and plan.step_keys() == truth
    swapped = json.loads(good)
    swapped["steps"].reverse()
    _, err, pc, oa = score_generated(json.dumps(swapped), truth)
    assert err is None and pc == 1.0 and oa == 0.0  # every step, in the reverse order
    plan, err, pc, oa = score_generated(good[:-7], truth)  # cut short, as a budget-limited decoder leaves it
    assert plan is None and "not JSON" in err and pc is None and oa is None
    rows = [
        GeneratedPlan(0, TASK, "train", good, None, 1.0, 1.0, 2),
        GeneratedPlan(1, TASK, "train", good[:-7], "not JSON", None, None, None),
    ]
    s = _summary_of(rows)
    assert (s["episodes"], s["parsed"]) == (2, 1)
    assert (s["pc_strict"], s["pc_parsed"], s["oa_strict"], s["oa_parsed"]) == (0.5, 1.0, 0.5, 1.0)


def test_the_last_demo_of_a_task_with_several_is_held_out():
    from gfvla_reproduce.policy_plans import held_out_episodes
    from lerobot_env_gfvla.imitation import DemoPlan

    demos = [
        DemoPlan(0, TRUTH_PLAN, "a", 100, None),
        DemoPlan(1, TRUTH_PLAN, "a", 101, None),
        DemoPlan(2, TRUTH_PLAN, "b", 110, None),
    ]
    assert held_out_episodes(demos) == {1}
    assert held_out_episodes(demos[2:]) == set()


def test_training_flags_carry_each_switch_and_bad_options_are_one_line(tmp_path, capsys):
    from gfvla_cli.main import main as gfvla
    from gfvla_reproduce.policy_training import VARIANTS, PolicyTraining, policy_training

    t = policy_training(True, steps=10)
    assert t.variants == tuple(VARIANTS) and t.steps == 10 and t.log_freq % 2 == 0
    flags = {v: t.flags(v, 30, 500) for v in VARIANTS}
    assert "--policy.use_graph=false" in flags["no_graph"] and "--policy.use_cot=false" in flags["no_cot"]
    assert "--policy.dual_head=false" in flags["single_head"]
    assert not any("use_graph" in f or "use_cot" in f or "dual_head" in f for f in flags["gfvla"])
    assert "--policy.action_stride=6" in flags["gfvla"] and "--policy.max_plan_len=500" in flags["gfvla"]
    assert "--policy.head_schedule=joint" in flags["gfvla"]  # the quick preset trains both heads every step
    assert "--policy.head_schedule=alternate" in policy_training(False).flags("gfvla", 30, 500)
    one_line_error(GfvlaError, lambda: PolicyTraining(steps=0), "--policy-steps 0")
    one_line_error(GfvlaError, lambda: policy_training(True, variants=["no_vision"]), "no_vision", "no_graph")
    for bad, needle in (
        (["--policy-steps", "5"], "need --policy-plans"),
        (["--policy-plans", "--policy-steps", "0"], "--policy-steps 0"),
    ):
        assert gfvla(["reproduce", "--out", str(tmp_path / "new"), "--quick", *bad]) == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "new").exists()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return converted_demo(tmp_path_factory.mktemp("policy_plans"), TASK, SEED, width=32, height=24)


@pytest.mark.slow
def test_policy_plans_end_to_end_on_a_tiny_dataset(dataset, tmp_path, monkeypatch):
    """Two lerobot-train runs of two steps (each start costs seconds, so the graph and head switches share one
    run, the CoT switch has the other): each checkpoint carries its switches, the barely trained plan head's
    text goes through the parser and counts as a failure in the scores, the executions and the table."""
    from gfvla_reproduce import policy_tables, policy_training
    from gfvla_reproduce.policy_plans import _execute_generated, evaluate_policy_plans
    from gfvla_reproduce.run import execute_demos, score
    from gfvla_reproduce.study import QUICK
    from lerobot_env_gfvla.imitation import read_demo_plans

    monkeypatch.setitem(
        policy_training.VARIANTS, "no_graph_single_head", {"use_graph": False, "dual_head": False}
    )
    study = replace(QUICK, tasks=(TASK,), new_layouts=0, ablation_layouts=0, ablations=False)
    executions = execute_demos(dataset, study)
    training = policy_training.PolicyTraining(
        steps=2, hidden_size=32, intermediate_size=64, variants=("no_graph_single_head", "no_cot")
    )
    pp = evaluate_policy_plans(dataset, study, executions, training, tmp_path / "policy")
    e, no_cot = pp["variants"]["no_graph_single_head"], pp["variants"]["no_cot"]
    assert (e["config"]["use_graph"], e["config"]["dual_head"], e["config"]["use_cot"]) == (
        False,
        False,
        True,
    )
    assert (no_cot["config"]["use_cot"], no_cot["config"]["use_graph"], no_cot["config"]["dual_head"]) == (
        False,
        True,
        True,
    )
    assert no_cot["plans"] is None and no_cot["action_loss"] is not None
    assert pp["train_episodes"] == [0] and pp["held_out_episodes"] == []
    [p] = e["plans"]
    assert e["plan_info"]["generated"] == 1
    assert p["error"] is not None, p["text"][:200]  # two training steps do not write a plan
    assert e["plan_info"]["parse_failures"] == 1
    s = e["scores"]["train"]
    assert (s["parsed"], s["pc_strict"], s["pc_parsed"]) == (0, 0.0, None)
    assert e["executions"][TASK] == {
        "seeds": [SEED],
        "parsed": False,
        "tsr": 0.0,
        "runs": 1,
        "rule_tsr": executions[TASK]["own"]["tsr"],
    }
    assert e["plan_loss"] is not None and e["action_loss"] is not None
    monkeypatch.setitem(policy_tables.LABELS, "no_graph_single_head", "no graph, single head")
    results = {
        "study": study.to_dict(),
        "scores": score(dataset),
        "executions": executions,
        "policy_plans": pp,
    }
    text = policy_tables.exp2_policy(results)
    assert "| rule planner (no LLM) | 1 (all) | 1 / 1 | 1.000 |" in text
    assert "| no graph, single head | 1 (train) | 0 / 1 | 0.000 | - |" in text
    assert (
        "no plan head: nothing generated" in text
        and "Parse failures: `no_graph_single_head` episode 0" in text
    )
    assert "evaluated on the episodes it trained on" in text
    # A generated plan that parses runs through the same executor as the rule planner's, in the same layout.
    [demo] = read_demo_plans(dataset)
    ran = _execute_generated([demo], {demo.episode: demo.plan}, executions, study)
    assert ran[TASK]["parsed"] and ran[TASK]["seeds"] == [SEED] and ran[TASK]["runs"] == 1
    assert ran[TASK]["tsr"] == ran[TASK]["rule_tsr"] == 1.0 and ran[TASK]["run_details"][0]["verifications"]
    # One that parses but names a block the scene does not have is a failed run with the reason, not a crash.
    wrong = Plan(TASK, [PlanStep("PickObjDual", {"left": None, "right": "red_cub"}, "", "")], "")
    ran = _execute_generated([demo], {demo.episode: wrong}, executions, study)
    assert (ran[TASK]["parsed"], ran[TASK]["tsr"], ran[TASK]["runs"]) == (True, 0.0, 1)
    assert "'red_cub' is not in this scene" in ran[TASK]["not_executable"]
    pp["variants"]["no_graph_single_head"]["executions"] = ran
    assert (
        "cannot run in the scene (counted as failed runs): `no_graph_single_head` shape_cube"
        in policy_tables.exp2_policy(results)
    )
