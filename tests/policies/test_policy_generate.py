"""The plan head at evaluation: `generate_plan_texts` gives one counted text per sample (refused in one line without a
plan head); in a rollout the plan is generated once per episode and is the very plan the action head reads."""

from __future__ import annotations

import torch
from conftest import one_line_error
from policy_helpers import batch, tiny_policy

from lerobot_policy_gfvla import byte_tokens
from lerobot_policy_gfvla.backbone_gfvla import ACTION_ADAPTER
from lerobot_policy_gfvla.errors import GfvlaPolicyError


def test_generate_plan_texts_gives_one_counted_text_per_sample():
    p = tiny_policy(max_plan_len=24, plan_fields="core").eval()
    texts = p.generate_plan_texts(batch(3))
    assert len(texts) == 3 and all(isinstance(t, str) for t in texts)
    assert p.plan_info["generated"] == 3
    assert all(
        len(t) <= 25 for t in texts
    )  # max_plan_len + 1 decoded bytes at most (one character or fewer each)
    # 25 bytes cannot hold a gfvla.plan/1 plan ('{"schema":"gfvla.plan/1"' alone is 24), so each one is a failure
    assert p.plan_info["parse_failures"] == 3


def test_a_policy_without_plan_head_refuses_in_one_line():
    p = tiny_policy(plan=None, use_cot=False).eval()
    one_line_error(GfvlaPolicyError, lambda: p.generate_plan_texts(batch(1)), "use_cot=false", "no plan head")


def _chunk_with_plan(policy, b, text: str) -> torch.Tensor:
    """The action head's chunk for `b` with `text` as the plan segment, assembled by hand."""
    ctx, mask = policy._context(b)
    ids, ids_mask = byte_tokens.pad_right(
        [[byte_tokens.PLAN_START_ID, *byte_tokens.encode(text), byte_tokens.EOS_ID]]
    )
    with torch.no_grad():
        hidden = policy._run(
            ACTION_ADAPTER, ctx, mask, (policy.backbone.embed(ids), ids_mask), with_queries=True
        )
        return policy.action_out(hidden[:, -policy.config.chunk_size :])


def test_the_action_head_reads_the_plan_the_plan_head_generated_once_per_episode(monkeypatch):
    p = tiny_policy(max_plan_len=16).eval()
    calls = []
    generate = p.generate_plan
    monkeypatch.setattr(p, "generate_plan", lambda ctx, mask: calls.append(1) or generate(ctx, mask))
    b = batch(1)
    chunk = p.predict_action_chunk(b)
    generated = p.last_generated_plans[0]
    seg_ids, _ = p._episode_plan
    assert byte_tokens.decode(seg_ids[0, 1:].tolist()) == generated  # the segment the action head read
    torch.testing.assert_close(chunk, _chunk_with_plan(p, b, generated))
    other = "Pick L:blue_cube" if generated != "Pick L:blue_cube" else "Pick R:red_cube"
    assert not torch.allclose(chunk, _chunk_with_plan(p, b, other), atol=1e-6)  # the plan does condition it
    p.predict_action_chunk(batch(1, seed=1))
    assert len(calls) == 1  # later calls of the episode reuse its plan
    p.reset()
    p.predict_action_chunk(b)
    assert len(calls) == 2  # a new episode plans anew


def test_without_cot_no_plan_is_generated_or_read():
    p = tiny_policy(plan=None, use_cot=False).eval()
    b = batch(1)
    chunk = p.predict_action_chunk(b)
    assert p.last_generated_plans == [] and p._episode_plan is None and p.plan_info["generated"] == 0
    ctx, mask = p._context(b)
    with torch.no_grad():
        hidden = p._run(ACTION_ADAPTER, ctx, mask, None, with_queries=True)
    torch.testing.assert_close(chunk, p.action_out(hidden[:, -p.config.chunk_size :]))
