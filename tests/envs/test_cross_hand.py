"""The cross-hand rule in the block world: the demonstrator's cross-hand steps and the executor's
`--arm-choice cross-hand` pick the arm through the one engine function, `gfvla_data.crosshand.choose_hand`."""

from __future__ import annotations

import dataclasses

from gfvla_data import crosshand
from gfvla_data.plan import Plan


def _start(layout, block):
    return next(p.pos for p in layout.placements if p.block.id == block)


def test_plan_cross_arm_is_the_hand_nearer_the_destination():
    from lerobot_env_gfvla.plan import make_plan
    from lerobot_env_gfvla.tasks import make_layout

    # letter_R seed 0 has blocks whose start and slot lie on opposite sides of the table.
    layout = make_layout("letter_R", 0)
    steps = make_plan(layout)
    crossing = [
        s for s in steps if (_start(layout, s.block)[0] < 0) != (s.slot.pos[0] < 0) and s.slot.pos[0] != 0
    ]
    assert crossing, "the layout should have a block to carry across the table"
    for s in crossing:
        assert s.cross_arm == ("left" if s.slot.pos[0] < 0 else "right")
        assert s.cross_arm != s.habit_arm


def test_demonstrator_and_executor_choose_through_the_same_function(monkeypatch):
    """Replace the engine's rule by one that always answers "left": both the demonstrator's plan and the
    executor follow it, so neither restates the rule."""
    from lerobot_env_gfvla.behavior import Execution, build_tree
    from lerobot_env_gfvla.env import GfvlaBlocksEnv
    from lerobot_env_gfvla.plan import make_plan, plan_json
    from lerobot_env_gfvla.skills import ArmCommands
    from lerobot_env_gfvla.tasks import make_layout

    calls = []

    def always_left(left_hand, right_hand, block, target):
        calls.append(tuple(target))
        return "left", (0.0, 0.0, 0.0, 0.0)

    layout = make_layout("letter_R", 0)
    assert any(s.cross_arm == "right" for s in make_plan(layout))
    monkeypatch.setattr(crosshand, "choose_hand", always_left)
    steps = make_plan(layout)
    assert [s.cross_arm for s in steps] == ["left"] * len(steps) and len(calls) == len(steps)

    # The executor: a plan whose first pick is on the right side; cross-hand hands it to the rule's arm.
    plan = Plan.from_dict(plan_json(layout, [dataclasses.replace(s, arm="right") for s in steps]))
    env = GfvlaBlocksEnv("letter_R", obs_type="agent_pos")
    try:
        env.reset(seed=0)
        w = env.world
        ex = Execution(w, env.layout.task, ArmCommands(w), env.control_dt, "plan", "cross-hand")
        tree = build_tree(plan, ex)
        calls.clear()
        tree.tick_once()
        assert len(calls) == 1 and len(ex.decisions) == 1
        assert ex.decisions[0].chosen == "left" and ex.decisions[0].used == "right"
        assert ex.outcomes[0].arm == "left"
    finally:
        env.close()
