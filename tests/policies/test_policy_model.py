"""GF-VLA's model on tiny configurations: sequence shapes and masks, graph tokens, padding, heads, save/load."""

from __future__ import annotations

import numpy as np
import torch
from lerobot.utils.constants import ACTION, OBS_LANGUAGE_ATTENTION_MASK
from policy_helpers import ENCODING, ROSTER, batch, graph_vector, tiny_policy

from gfvla_data.scene_graph import RELATIONS
from lerobot_policy_gfvla.graph_tokens import SCENE_GRAPH_KEY, entity_features


def test_context_layout_and_masks():
    p = tiny_policy()
    b = batch(2, tasks=["move the red block", "move"])
    ctx, mask = p._context(b)
    n, cams, img = ENCODING.max_entities, 1, 2 * 2
    instr = b[OBS_LANGUAGE_ATTENTION_MASK].shape[1]
    assert ctx.shape == (2, 1 + 1 + n + cams * img + instr, 32)
    graph_mask = mask[:, 2 : 2 + n]
    assert graph_mask.tolist() == [[True] * len(ROSTER) + [False]] * 2  # the padding slot is masked
    assert mask[0, -instr:].all() and mask[1, -instr:].sum() == len("move")  # instruction padding is masked
    assert mask[:, 0].all()  # the state token comes first: position 0 is never padding


def test_entity_features_hold_rows_and_columns_of_each_relation():
    vec = torch.as_tensor(graph_vector(edges=(("right_gripper", "red_cube", "docked"),)))[None]
    feats, mask = entity_features(vec, ENCODING.max_entities)
    n, r = ENCODING.max_entities, RELATIONS.index("docked")
    src, dst = ROSTER.index("right_gripper"), ROSTER.index("red_cube")
    rows, cols = feats[0, :, 8 : 8 + 4 * n], feats[0, :, 8 + 4 * n :]
    assert rows[src, r * n + dst] == 1 and rows.sum() == 1  # the source's row: it acts on red_cube
    assert cols[dst, r * n + src] == 1 and cols.sum() == 1  # the target's column: it is acted on
    assert mask[0].tolist() == [True] * len(ROSTER) + [False]


def test_graph_tokens_respond_to_graph_edits_and_vanish_without_the_graph():
    p = tiny_policy(max_plan_len=8).eval()  # short generated plans: this test is about the graph
    base = batch(1)
    edited = {**base, SCENE_GRAPH_KEY: torch.as_tensor(graph_vector(edges=()))[None]}  # the edge is gone
    t0, _ = p.graph(base[SCENE_GRAPH_KEY])
    t1, _ = p.graph(edited[SCENE_GRAPH_KEY])
    changed = (t0 - t1).abs().amax(-1)[0] > 1e-6
    src, dst = ROSTER.index("right_gripper"), ROSTER.index("red_cube")
    assert changed.tolist() == [i in (src, dst) for i in range(ENCODING.max_entities)]
    p._episode_plan = None
    a0 = p.predict_action_chunk(base)
    p.reset()
    a1 = p.predict_action_chunk(edited)
    assert (a0 - a1).abs().max() > 1e-5  # the actions see the relation

    q = tiny_policy(use_graph=False, max_plan_len=8).eval()
    assert q.graph is None
    ctx_q, _ = q._context(base)
    ctx_p, _ = p._context(base)
    assert ctx_p.shape[1] - ctx_q.shape[1] == ENCODING.max_entities
    q.reset()
    b0 = q.predict_action_chunk(base)
    q.reset()
    assert torch.equal(b0, q.predict_action_chunk(edited))


def test_padding_does_not_change_a_samples_output():
    """Masks and positions: a sample's actions are the same alone and beside a longer instruction."""
    p = tiny_policy(use_cot=False).eval()
    both = batch(2, tasks=["move", "move the red block to the marked spot"])
    alone = {k: (v[:1] if isinstance(v, torch.Tensor) else v) for k, v in both.items()}
    alone[OBS_LANGUAGE_ATTENTION_MASK] = alone[OBS_LANGUAGE_ATTENTION_MASK][:, :4]
    alone["observation.language.tokens"] = alone["observation.language.tokens"][:, :4]
    torch.testing.assert_close(
        p.predict_action_chunk(both)[:1], p.predict_action_chunk(alone), atol=1e-5, rtol=1e-4
    )


def test_heads_alternate_with_the_step_counter_and_joint_gives_both():
    p = tiny_policy(plan_every=2).train()
    seen = []
    for _ in range(4):
        loss, out = p.forward(batch(2))
        loss.backward()
        seen.append(sorted(k for k in out if k.endswith("_loss")))
        p.update()
    assert seen == [["plan_loss"], ["action_loss"]] * 2
    assert int(p.train_step) == 4
    q = tiny_policy(plan_every=4).train()
    seen = []
    for _ in range(8):
        _, out = q.forward(batch(2))
        seen.append(sorted(k for k in out if k.endswith("_loss")))
        q.update()
    assert seen == [["plan_loss"], ["action_loss"], ["action_loss"], ["action_loss"]] * 2
    j = tiny_policy(head_schedule="joint").train()
    _, out = j.forward(batch(2))
    assert {"plan_loss", "action_loss"} <= set(out)
    s = tiny_policy(dual_head=False, head_schedule="joint").train()
    _, out = s.forward(batch(2))
    assert {"plan_loss", "action_loss"} <= set(out)
    assert [n for n in dict(s.named_parameters()) if "lora_A" in n and ".plan." in n] == []


def test_each_head_trains_its_own_adapter_and_both_stay_in_the_optimizer():
    p = tiny_policy().train()
    params = dict(p.named_parameters())
    optimised = {id(t) for t in p.get_optim_params()}
    for adapter in ("plan", "action"):
        names = [n for n in params if f"lora_B.{adapter}." in n]
        assert names and all(id(params[n]) in optimised for n in names), adapter
    for step_head in ("plan", "action"):
        p.zero_grad(set_to_none=True)
        loss, _ = p.forward(batch(2))
        loss.backward()
        other = "action" if step_head == "plan" else "plan"
        # lora_B starts at zero, so on the first step only lora_B receives a non-zero gradient.
        assert any(
            params[n].grad is not None and params[n].grad.abs().sum() > 0
            for n in params
            if f"lora_B.{step_head}." in n
        ), step_head
        assert all(params[n].grad is None for n in params if f"lora_A.{other}." in n), step_head
        p.update()


def test_action_loss_ignores_padded_actions():
    p = tiny_policy(use_cot=False).train()
    b = batch(2)
    b[f"{ACTION}_is_pad"][:, 2:] = True
    loss0, _ = p.forward(b)
    b[ACTION][:, 2:] += 100.0
    loss1, _ = p.forward(b)
    assert torch.allclose(loss0, loss1)


def test_save_and_load_give_identical_outputs(tmp_path):
    from lerobot_policy_gfvla.modeling_gfvla import GfvlaPolicy

    p = tiny_policy(seed=3, max_plan_len=8).eval()
    for _ in range(3):
        p.update()
    b = batch(2)
    p.reset()
    before = p.predict_action_chunk(b)
    plans_before = list(p.last_generated_plans)
    p.save_pretrained(tmp_path)
    q = GfvlaPolicy.from_pretrained(tmp_path)
    assert int(q.train_step) == 3
    assert q.config.scene_graph_dim == ENCODING.size
    q.reset()
    torch.testing.assert_close(q.predict_action_chunk(b), before, atol=0, rtol=0)
    assert q.last_generated_plans == plans_before
    assert np.isfinite(before.numpy()).all()
