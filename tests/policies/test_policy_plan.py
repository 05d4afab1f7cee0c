"""The plan head's text: targets read from a dataset's gf.plan column, parsing of generated plans (counted, logged),
and a tiny model trained on one plan generating a plan that parses."""

from __future__ import annotations

import json
import logging

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from conftest import one_line_error
from policy_helpers import ONE_STEP_PLAN, batch, tiny_config, tiny_policy

from lerobot_policy_gfvla.errors import GfvlaPolicyError
from lerobot_policy_gfvla.plan_targets import PlanParseStats, parse_plan, plan_target_text, read_episode_plans


def write_data(root, columns: dict) -> None:
    f = root / "data" / "chunk-000" / "file-000.parquet"
    f.parent.mkdir(parents=True)
    pq.write_table(pa.table(columns), f)


def test_targets_come_from_the_plan_column_core_or_full(tmp_path):
    text = json.dumps(ONE_STEP_PLAN)
    write_data(tmp_path, {"episode_index": [0, 0, 1], "gf.plan": [text, text, text]})
    core = read_episode_plans(tmp_path, "core")
    assert sorted(core) == [0, 1]
    d = json.loads(core[0])
    assert d["steps"] == [
        {"node": "PickObjDual", "param": {"left": None, "right": "red_cube"}, "reason": "", "verify": ""}
    ]
    assert "task" not in d and "final_analysis" not in d  # the instruction is in the prompt already
    full = read_episode_plans(tmp_path, "full")
    assert json.loads(full[1]) == ONE_STEP_PLAN
    for t in (core[0], full[0]):
        plan, err = parse_plan(t)
        assert err is None and plan.step_keys() == [("PickObjDual", "right", "red_cube")]


def test_a_dataset_without_plans_or_with_a_broken_plan_is_one_line(tmp_path):
    write_data(tmp_path / "a", {"episode_index": [0]})
    one_line_error(
        GfvlaPolicyError,
        lambda: read_episode_plans(tmp_path / "a", "core"),
        "gf.plan",
        "--policy.use_cot=false",
    )
    write_data(tmp_path / "b", {"episode_index": [0], "gf.plan": ['{"schema": "other"}']})
    one_line_error(
        GfvlaPolicyError,
        lambda: read_episode_plans(tmp_path / "b", "core"),
        "episode 0",
        "not a gfvla.plan/1 plan",
    )
    one_line_error(GfvlaPolicyError, lambda: read_episode_plans(tmp_path / "none", "core"), "--dataset.root")


def test_parse_failures_are_counted_and_logged(caplog):
    stats = PlanParseStats()
    with caplog.at_level(logging.WARNING, logger="lerobot_policy_gfvla.plan_targets"):
        assert stats.record(plan_target_text(ONE_STEP_PLAN, "core")) is not None
        assert stats.record('{"schema": "gfvla.plan/1", "steps": [{"node": "PickObjDual"}]}') is None
        assert stats.record('{"schema": "gfvla.plan/1", "st') is None
    assert stats.to_dict()["generated"] == 3 and stats.to_dict()["parse_failures"] == 2
    assert stats.to_dict()["parse_failure_rate"] == pytest.approx(2 / 3)
    assert "not JSON" in stats.last_error
    assert sum("does not parse" in r.message for r in caplog.records) == 2


def test_a_dataset_plan_over_max_plan_len_is_refused_when_the_policy_is_built(tmp_path):
    """Before the first training step, naming the episode and the length that would fit."""
    from types import SimpleNamespace

    from lerobot_policy_gfvla.modeling_gfvla import GfvlaPolicy

    short = json.dumps(ONE_STEP_PLAN)
    long = json.dumps({**ONE_STEP_PLAN, "steps": ONE_STEP_PLAN["steps"] * 8})
    write_data(tmp_path, {"episode_index": [0, 1, 2], "gf.plan": [short, long, short]})
    longest = len(read_episode_plans(tmp_path, "compact")[1])
    assert longest > len(read_episode_plans(tmp_path, "compact")[0])
    meta = SimpleNamespace(fps=5, root=tmp_path)
    cap = longest - 1
    one_line_error(
        GfvlaPolicyError,
        lambda: GfvlaPolicy(tiny_config(max_plan_len=cap), dataset_meta=meta),
        "1 of the dataset's 3 plans",
        "episode 1",
        f"--policy.max_plan_len={longest} or more",
    )
    assert sorted(GfvlaPolicy(tiny_config(max_plan_len=longest), dataset_meta=meta).plans) == [0, 1, 2]


def test_a_plan_longer_than_max_plan_len_is_one_line():
    p = tiny_policy(max_plan_len=10).train()  # the compact one-step plan is 15 bytes
    one_line_error(GfvlaPolicyError, lambda: p.forward(batch(2)), "--policy.max_plan_len=10")


@pytest.mark.slow
def test_plan_head_trained_on_one_plan_generates_a_plan_that_parses():
    """Honest end to end: the generated text goes through the plan parser (compact text by default) and
    Plan.from_dict, and the stats say so."""
    p = tiny_policy(seed=0, hidden_size=64, intermediate_size=128, head_schedule="alternate")
    opt = torch.optim.AdamW(p.get_optim_params(), lr=3e-3)
    b = batch(4)
    p.train()
    plan_loss = float("inf")
    for _ in range(800):
        if p.heads_for_step() == ("plan",):
            loss, out = p.forward(b)
            loss.backward()
            opt.step()
            opt.zero_grad(set_to_none=True)
            plan_loss = out["plan_loss"]
        p.update()
        if plan_loss < 0.002:
            break
    p.eval()
    p.reset()
    p.predict_action_chunk({k: v[:2] for k, v in b.items()})  # two of the observations it was trained on
    assert p.plan_info["generated"] == 2 and p.plan_info["parse_failures"] == 0, (
        p.plan_info,
        p.last_generated_plans,
    )
    plan, err = parse_plan(p.last_generated_plans[0])
    assert err is None and plan.step_keys() == [("PickObjDual", "right", "red_cube")]
