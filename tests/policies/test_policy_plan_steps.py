"""`--policy.action_plan=steps`: the action head reads one token per plan node instead of the plan's bytes.

The rows hold each node's decisions where the layout says; a plan the rows cannot hold is refused in one line
in training; at evaluation the action head reads the rows of the very plan the plan head generated, and a plan that
does not parse gives it none (counted); the plan head itself trains on the bytes as before."""

from __future__ import annotations

import pytest
import torch
from conftest import one_line_error
from policy_helpers import batch, tiny_policy

from gfvla_data.plan import Plan
from lerobot_policy_gfvla.backbone_gfvla import ACTION_ADAPTER, PLAN_ADAPTER
from lerobot_policy_gfvla.errors import GfvlaPolicyError
from lerobot_policy_gfvla.plan_steps import (
    MAX_PLAN_STEPS,
    METRES_TO_UNITS,
    NODES,
    PlanStepFeatures,
    plan_object_names,
)
from lerobot_policy_gfvla.plan_targets import parse_plan

TWO_STEP_PLAN = {
    "schema": "gfvla.plan/1",
    "task": "t",
    "steps": [
        {"node": "PickObjDual", "param": {"left": "blue_cube", "right": None}, "reason": "", "verify": ""},
        {
            "node": "PlaceObjDual",
            "param": {
                "left": {
                    "object": "blue_cube",
                    "target": "red_cube",
                    "pose": [0.1, 0.2, 0.075, 0.0, 0.0, 0.3],
                    "relative": {"to": "red_cube", "offset": [0.0, 0.0, 0.05, 0.1], "ref_yaw": 0.2},
                },
                "right": None,
            },
            "reason": "",
            "verify": "",
        },
    ],
}


def test_rows_hold_each_nodes_decisions_where_the_layout_says():
    plan = Plan.from_dict(TWO_STEP_PLAN)
    names = plan_object_names([plan])
    assert names == ["blue_cube", "red_cube"]
    f = PlanStepFeatures(names)
    rows = f.rows(plan)
    k = len(names) + 1
    assert rows.shape == (2, f.dim) and f.dim == len(NODES) + 2 * f.hand_dim
    left = len(NODES)  # the left hand's block starts after the node one-hot
    pick, place = rows
    assert pick[NODES.index("PickObjDual")] == 1 and pick[NODES.index("PlaceObjDual")] == 0
    assert pick[left] == 1 and pick[left + 1 + names.index("blue_cube")] == 1
    assert pick[left + 1 + k + k] == 1  # target: none
    assert not pick[left + f.hand_dim :].any()  # the right hand is empty
    target = left + 1 + k
    assert place[target + names.index("red_cube")] == 1
    pose = target + k + 1
    torch.testing.assert_close(place[pose : pose + 6], torch.tensor([1.0, 2.0, 0.75, 0.0, 0.0, 0.3]))
    assert place[pose + 6] == 1 and place[pose + 7 + names.index("red_cube")] == 1
    offset = pose + 7 + k + 1
    expected = torch.tensor([0.0, 0.0, 0.05 * METRES_TO_UNITS, 0.1, 0.2])
    torch.testing.assert_close(place[offset : offset + 5], expected)
    assert offset + 5 == left + f.hand_dim  # the layout fills the hand's block exactly


def test_a_name_outside_the_vocabulary_takes_the_unknown_slot():
    f = PlanStepFeatures(["red_cube"])
    plan = Plan.from_dict({**TWO_STEP_PLAN, "steps": TWO_STEP_PLAN["steps"][:1]})
    row = f.rows(plan)[0]
    assert row[len(NODES) + 1 + 1] == 1  # object slot 1 = unknown (blue_cube is not listed)


def test_plans_the_rows_cannot_hold_are_refused_in_one_line():
    f = PlanStepFeatures(["blue_cube"])
    other = {**TWO_STEP_PLAN, "steps": [{**TWO_STEP_PLAN["steps"][0], "node": "HandoverDual"}]}
    one_line_error(
        GfvlaPolicyError, lambda: f.rows(Plan.from_dict(other)), "HandoverDual", "action_plan=bytes"
    )
    place = TWO_STEP_PLAN["steps"][1]
    short_pose = {
        **place,
        "param": {"left": {**place["param"]["left"], "pose": [0.1, 0.2, 0.0]}, "right": None},
    }
    bad = {**TWO_STEP_PLAN, "steps": [short_pose]}
    one_line_error(GfvlaPolicyError, lambda: f.rows(Plan.from_dict(bad)), "step 0 left", "6-number pose")
    long = {**TWO_STEP_PLAN, "steps": TWO_STEP_PLAN["steps"][:1] * (MAX_PLAN_STEPS + 1)}
    one_line_error(GfvlaPolicyError, lambda: f.rows(Plan.from_dict(long)), "33 steps", "action_plan=bytes")


def test_training_reads_node_tokens_and_the_plan_head_still_reads_bytes(monkeypatch):
    p = tiny_policy(plan=TWO_STEP_PLAN, action_plan="steps")
    assert p.config.plan_objects == ["blue_cube", "red_cube"]  # kept in the config, saved with the checkpoint
    lengths = {}
    run = p._run

    def counting_run(adapter, ctx, ctx_mask, plan, with_queries):
        lengths[adapter] = plan[0].shape[1]  # the plan part's positions
        return run(adapter, ctx, ctx_mask, plan, with_queries)

    monkeypatch.setattr(p, "_run", counting_run)
    p.train()
    for _ in range(p.config.plan_every):
        loss, _ = p.forward(batch(2))
        loss.backward()
        p.update()
    assert lengths[ACTION_ADAPTER] == 2  # two nodes
    assert lengths[PLAN_ADAPTER] == len(p.plans[0])  # start, bytes, end
    assert p.step_tokens.proj.weight.grad is not None and p.step_tokens.proj.weight.grad.abs().sum() > 0


def test_a_generated_plan_that_does_not_parse_gives_the_action_head_no_plan_tokens():
    p = tiny_policy(plan=TWO_STEP_PLAN, action_plan="steps", max_plan_len=8).eval()
    b = batch(1)
    chunk = p.predict_action_chunk(b)
    assert p.plan_info["parse_failures"] == 1  # 8 bytes cannot hold a plan
    rows, mask = p._episode_plan
    assert not mask.any()
    ctx, cmask = p._context(b)
    with torch.no_grad():
        hidden = p._run(ACTION_ADAPTER, ctx, cmask, p._step_tokens((rows, mask)), with_queries=True)
    torch.testing.assert_close(chunk, p.action_out(hidden[:, -p.config.chunk_size :]))


@pytest.mark.slow
def test_the_action_head_reads_the_nodes_of_the_plan_the_plan_head_generated():
    p = tiny_policy(plan=TWO_STEP_PLAN, action_plan="steps", hidden_size=64, intermediate_size=128)
    opt = torch.optim.AdamW(p.get_optim_params(), lr=3e-3)
    b = batch(4)
    p.train()
    for _ in range(1600):
        loss, out = p.forward(b)
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        p.update()
        if out.get("plan_loss", 1.0) < 0.002:
            break
    p.eval()
    p.reset()
    one = {k: v[:1] for k, v in b.items()}
    chunk = p.predict_action_chunk(one)
    plan, err = parse_plan(p.last_generated_plans[0])
    assert err is None, p.last_generated_plans
    rows, mask = p._episode_plan
    torch.testing.assert_close(rows[0][mask[0]], p.step_features.rows(plan))  # the generated plan's nodes

    def chunk_with(rows):
        ctx, cmask = p._context(one)
        plan_tokens = p._step_tokens((rows[None], torch.ones(1, rows.shape[0], dtype=torch.bool)))
        with torch.no_grad():
            hidden = p._run(ACTION_ADAPTER, ctx, cmask, plan_tokens, with_queries=True)
        return p.action_out(hidden[:, -p.config.chunk_size :])

    torch.testing.assert_close(chunk, chunk_with(p.step_features.rows(plan)))
    moved = p.step_features.rows(plan).clone()
    k = len(p.config.plan_objects) + 1
    moved[1, len(NODES) + 1 + k + k + 1] += 1.0  # the place pose's x, 10 cm further
    assert not torch.allclose(chunk, chunk_with(moved), atol=1e-6)  # the nodes do condition the actions
