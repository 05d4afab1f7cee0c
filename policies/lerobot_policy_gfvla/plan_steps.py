"""The plan as the action head reads it with `--policy.action_plan=steps`: one token per behaviour-tree node.

As bytes, a three-block plan is about 250 of the action head's ~310 positions, so most of an action step's compute
goes to re-reading the plan. Its decisions are few and typed: per node, PickObjDual or PlaceObjDual, and per hand
the object, the target it is placed against, the pose and the relative placement. This module turns a parsed plan
into one feature row per node, which a linear layer (plus a position per node) makes a token: the same decisions,
in about 6 positions instead of 250. The plan head still writes the plan as text; what it generated is parsed and
encoded the same way at evaluation.

Objects are one-hot over the names the training plans use (`plan_objects`, kept in the config so that a
checkpoint reads plans without its dataset); a name outside them takes the `unknown` slot. Lengths are in
decimetres and angles in radians, so that every number is of order one.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import Tensor, nn

from gfvla_data.plan import Plan
from lerobot_policy_gfvla.errors import GfvlaPolicyError

NODES = ("PickObjDual", "PlaceObjDual")
SIDES = ("left", "right")
METRES_TO_UNITS = 10.0  # decimetres: table positions of 0.02-0.6 m become 0.2-6
MAX_PLAN_STEPS = 32


def plan_object_names(plans: Iterable[Plan]) -> list[str]:
    """The sorted object and target names of the plans (the one-hot vocabulary)."""
    names: set[str] = set()
    for plan in plans:
        for step in plan.steps:
            for side in SIDES:
                v = step.param.get(side)
                if isinstance(v, str):
                    names.add(v)
                elif isinstance(v, dict):
                    names.update(n for n in (v.get("object"), v.get("target")) if n)
                    if v.get("relative"):
                        names.add(v["relative"]["to"])
    return sorted(names)


def hand_feature_dim(num_objects: int) -> int:
    """Features per hand: present, object (or unknown), target (or unknown, or none), pose (6), relative
    placement present, its reference (or unknown, or none), its offset (4) and reference yaw."""
    k = num_objects + 1
    return 1 + k + (k + 1) + 6 + 1 + (k + 1) + 4 + 1


def step_feature_dim(num_objects: int) -> int:
    """Features per node: node one-hot, then the left hand's, then the right hand's."""
    return len(NODES) + 2 * hand_feature_dim(num_objects)


class PlanStepFeatures:
    """Parsed plans to (steps, features) rows over a fixed object vocabulary."""

    def __init__(self, objects: list[str]):
        self.objects = list(objects)
        self.index = {n: i for i, n in enumerate(self.objects)}
        self.hand_dim = hand_feature_dim(len(self.objects))
        self.dim = step_feature_dim(len(self.objects))

    def _one_hot(self, row: Tensor, at: int, name: str | None, with_none: bool) -> int:
        """One-hot of `name` over the objects and `unknown` (and, with `with_none`, a last `none` slot) from
        `row[at]`; returns the offset after it."""
        k = len(self.objects) + 1
        if name is not None:
            row[at + self.index.get(name, k - 1)] = 1.0
        elif with_none:
            row[at + k] = 1.0
        return at + k + (1 if with_none else 0)

    def rows(self, plan: Plan, where: str = "plan") -> Tensor:
        """(len(plan.steps), dim) float rows; a node other than Pick/PlaceObjDual is refused."""
        if len(plan.steps) > MAX_PLAN_STEPS:
            raise GfvlaPolicyError(
                f"{where}: {len(plan.steps)} steps, over the {MAX_PLAN_STEPS} --policy.action_plan=steps "
                "reads; use --policy.action_plan=bytes"
            )
        out = torch.zeros(len(plan.steps), self.dim)
        for s, step in enumerate(plan.steps):
            if step.node not in NODES:
                raise GfvlaPolicyError(
                    f"{where}: step {s} is a {step.node} node; --policy.action_plan=steps reads {list(NODES)} "
                    "only; use --policy.action_plan=bytes"
                )
            out[s, NODES.index(step.node)] = 1.0
            for h, side in enumerate(SIDES):
                v = step.param.get(side)
                if v is not None:
                    part = v if isinstance(v, dict) else {"object": v}
                    self._hand(out[s], len(NODES) + h * self.hand_dim, part, f"{where}: step {s} {side}")
        return out

    def _hand(self, row: Tensor, at: int, part: dict, where: str) -> None:
        try:
            pose = [float(x) for x in part.get("pose") or [0.0] * 6]
            rel = part.get("relative")
            off = [float(x) for x in rel["offset"]] + [float(rel["ref_yaw"])] if rel else []
        except (TypeError, ValueError, KeyError) as exc:
            raise GfvlaPolicyError(f"{where}: its numbers cannot be read ({exc})") from None
        if len(pose) != 6 or (rel and len(off) != 5):
            raise GfvlaPolicyError(f"{where}: a place needs a 6-number pose and a 4-number relative offset")
        row[at] = 1.0
        at = self._one_hot(row, at + 1, part.get("object"), with_none=False)
        at = self._one_hot(row, at, part.get("target"), with_none=True)
        row[at : at + 6] = torch.tensor([*(x * METRES_TO_UNITS for x in pose[:3]), *pose[3:6]])
        at += 6
        row[at] = 1.0 if rel else 0.0
        at = self._one_hot(row, at + 1, rel.get("to") if rel else None, with_none=True)
        if rel:
            row[at : at + 5] = torch.tensor([*(x * METRES_TO_UNITS for x in off[:3]), *off[3:]])


def pad_rows(rows: list[Tensor], dim: int) -> tuple[Tensor, Tensor]:
    """(B, S, dim) rows padded with zeros and their (B, S) mask; S is at least 1 so that a batch of empty plans
    (none parsed) still has a shape."""
    s = max([1, *(r.shape[0] for r in rows)])
    out = torch.zeros(len(rows), s, dim)
    mask = torch.zeros(len(rows), s, dtype=torch.bool)
    for i, r in enumerate(rows):
        out[i, : r.shape[0]] = r
        mask[i, : r.shape[0]] = True
    return out, mask


class PlanStepTokens(nn.Module):
    """Feature rows to tokens: a linear layer plus a learned position per node."""

    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.proj = nn.Linear(dim, hidden)
        self.position = nn.Parameter(torch.zeros(MAX_PLAN_STEPS, hidden))

    def forward(self, rows: Tensor) -> Tensor:
        return self.proj(rows) + self.position[: rows.shape[1]]
