"""Plans: the ordered pick/place steps of a layout, and which hand or arm does each (gfvla.plan/1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gfvla_data import crosshand
from gfvla_data.plan import relative_offset
from lerobot_env_gfvla.tasks import Layout, Slot


@dataclass(frozen=True)
class PlanStep:
    block: str
    slot: Slot
    habit_arm: str  # the hand nearest the block's start (what people mostly do)
    cross_arm: str  # what the cross-hand rule (gfvla_data.crosshand) picks from the hands at rest
    arm: str  # the arm/hand that executes the step


# Where the demonstrator's hands rest between steps (they return there after each placement): the cross-hand
# rule is applied from these positions, as the executor applies it from the arms' positions when a pick starts.
HANDS_AT_REST = {"left": (-0.30, -0.27, 0.14), "right": (0.30, -0.27, 0.14)}


def habit_arm(x: float) -> str:
    return "left" if x < 0 else "right"


def make_plan(layout: Layout, rng: np.random.Generator | None = None, p_cross: float = 0.0) -> list[PlanStep]:
    """Steps in slot order. With `rng`, a step uses the cross-hand rule with probability `p_cross`."""
    start = {p.block.id: p.pos for p in layout.placements}
    steps = []
    for s in layout.slots:
        h = habit_arm(start[s.block][0])
        c, _ = crosshand.choose_hand(HANDS_AT_REST["left"], HANDS_AT_REST["right"], start[s.block], s.pos)
        arm = h
        if layout.task.single_arm:
            arm = c = h
        elif rng is not None and rng.random() < p_cross:
            arm = c
        steps.append(PlanStep(s.block, s, h, c, arm))
    return steps


def _goal_pose(layout: Layout, block: str) -> list[float]:
    """The block's goal pose (its slot) or, for a block without a slot (a reference that stays put), its start."""
    slot = next((s for s in layout.slots if s.block == block), None)
    if slot is not None:
        return [float(v) for v in (*slot.pos, 0.0, 0.0, slot.yaw)]
    start = next(p for p in layout.placements if p.block.id == block)
    return [float(v) for v in (*start.pos, *start.rpy)]


def plan_json(layout: Layout, steps: list[PlanStep]) -> dict:
    """The ground-truth plan: absolute slot poses, and each placement against its slot's reference block also
    relative to it (the reference is placed earlier or never moves)."""
    out = []
    for st in steps:
        target = st.slot.ref
        pose = [round(float(v), 4) for v in (*st.slot.pos, 0.0, 0.0, st.slot.yaw)]
        other = "right" if st.arm == "left" else "left"
        place = {"object": st.block, "target": target, "pose": pose}
        if target:
            ref = _goal_pose(layout, target)
            place["relative"] = {
                "to": target,
                "offset": relative_offset(pose, ref),
                "ref_yaw": round(ref[5], 4),
            }
        out.append(
            {
                "node": "PickObjDual",
                "param": {st.arm: st.block, other: None},
                "reason": f"{st.block} is needed for the task and the {st.arm} hand is free",
                "verify": f"{st.block} is held by the {st.arm} hand",
            }
        )
        out.append(
            {
                "node": "PlaceObjDual",
                "param": {st.arm: place, other: None},
                "reason": f"put {st.block} " + (f"relative to {target}" if target else "at its goal pose"),
                "verify": f"{st.block} rests within tolerance of its goal",
            }
        )
    return {
        "schema": "gfvla.plan/1",
        "task": layout.name,
        "instruction": layout.task.instruction,
        "steps": out,
        "final_analysis": f"{len(steps)} block(s) placed: {', '.join(s.block for s in steps)}",
    }
