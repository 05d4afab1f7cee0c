"""GF-VLA's training preset and what one optimizer step of each head moves, stepped as lerobot-train's
update_policy does (the preset's AdamW with weight decay, grad clipping, zero_grad, the scheduler, policy.update())."""

from __future__ import annotations

import pytest
import torch
from policy_helpers import batch, tiny_policy

from lerobot_policy_gfvla.backbone_gfvla import PLAN_ADAPTER


def _preset_optimizer(policy, steps: int):
    opt = policy.config.get_optimizer_preset().build(policy.get_optim_params())
    return opt, policy.config.get_scheduler_preset().build(opt, steps)


def _train_step(policy, opt, sched, b) -> dict:
    policy.train()
    loss, out = policy.forward(b)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(policy.parameters(), policy.config.optimizer_grad_clip_norm)
    opt.step()
    opt.zero_grad()
    sched.step()
    policy.update()
    return out


def _plan_loss(policy, b) -> float:
    policy.eval()
    with torch.no_grad():
        ctx, mask = policy._context(b)
        ids, ids_mask = policy._plan_targets(b, ctx.device)
        hidden = policy._run(
            policy._adapter(PLAN_ADAPTER),
            ctx,
            mask,
            (policy.backbone.embed(ids), ids_mask),
            with_queries=False,
        )
        return float(policy._plan_loss(hidden, ctx.shape[1], ids, ids_mask))


def test_the_learning_rate_is_held_then_anneals_towards_zero_by_the_last_step():
    steps = 40
    p = tiny_policy(optimizer_lr=3e-3, scheduler_warmup_steps=4, scheduler_anneal_fraction=0.25)
    opt, sched = _preset_optimizer(p, steps)
    lrs = []
    for _ in range(steps):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[:4] == pytest.approx([0.0, 7.5e-4, 1.5e-3, 2.25e-3])  # linear warm-up
    assert lrs[4:31] == [3e-3] * 27  # the peak held until the last quarter starts
    assert all(a > b for a, b in zip(lrs[30:], lrs[31:]))
    assert lrs[-1] < 3e-3 * 0.03  # the weights saved after the last step were taken at a small rate


def test_the_schedule_is_saved_with_the_training_config_and_read_back():
    import draccus
    from lerobot.optim.schedulers import LRSchedulerConfig

    preset = tiny_policy(scheduler_anneal_fraction=0.5).config.get_scheduler_preset()
    encoded = draccus.encode(preset)
    back = draccus.decode(LRSchedulerConfig, {"type": preset.type, **encoded})
    assert preset.type == "gfvla_hold_then_anneal" and back == preset


def test_an_action_step_leaves_the_plan_adapter_and_the_plan_output_layer_untouched():
    """Only parameters with a gradient move: AdamW's weight decay and momentum skip the inactive adapter (its
    gradient is None after zero_grad, not zero). The shared backbone and encoders are trained by both heads."""
    p = tiny_policy()
    opt, sched = _preset_optimizer(p, 10)
    b = batch(2)
    assert "plan_loss" in _train_step(
        p, opt, sched, b
    )  # step 0: the plan head, so the plan adapter has Adam state
    frozen = {
        n: t.detach().clone() for n, t in p.named_parameters() if f".{PLAN_ADAPTER}." in n or "lm_head" in n
    }
    assert "action_loss" in _train_step(p, opt, sched, b)
    params = dict(p.named_parameters())
    assert frozen and all(torch.equal(params[n], t) for n, t in frozen.items())
    moved = [n for n, t in params.items() if ".action." in n and "lora_B" in n]
    assert moved and all(params[n].abs().sum() > 0 for n in moved)


def test_a_batch_has_the_same_losses_after_save_and_load_of_a_policy_saved_between_heads(tmp_path):
    """Saved after an action step (the action adapter active), loaded with the plan adapter active: the weights
    and both losses are the ones training ended with."""
    from lerobot_policy_gfvla.modeling_gfvla import GfvlaPolicy

    p = tiny_policy(optimizer_lr=3e-3)
    opt, sched = _preset_optimizer(p, 10)
    b = batch(2)
    for _ in range(3):
        _train_step(p, opt, sched, b)
    assert p.backbone.active == "plan"
    _train_step(p, opt, sched, b)
    assert p.backbone.active == "action"
    plan_before = _plan_loss(p, b)
    action_before = float(p.forward(b)[1]["action_loss"])
    p.save_pretrained(tmp_path)
    q = GfvlaPolicy.from_pretrained(tmp_path)
    q.plans = p.plans
    assert q.backbone.active == q.backbone.lm.active_adapter == "plan"
    assert _plan_loss(q, b) == plan_before
    assert float(q.forward(b)[1]["action_loss"]) == action_before
