"""The cross-hand rule: which arm fetches a block, and how a demonstration's hand choice scores against it.

The paper (GF-VLA, arXiv 2508.05342) introduces a cross-hand selection policy "to improve execution efficiency
in bimanual settings" that infers the gripper assignment without explicit geometric reasoning; its abstract
does not say how (the method section could not be consulted when this was written). Here the choice is made
from four distances (left hand and right hand to the block, left hand and right hand to the target) in the way
the stated purpose supports: **the hand nearer the target fetches** (a target nearer the right hand than the
left: the right hand), reaching across for a block on the other side if need be. The arm then places, the
precise part of the move, in its own half of the table, so the arms never work over each other's placements,
and the other arm stays free on its side for the next block. (The opposite reading had the right arm build the
left half of a letter beside the idle left gripper and knock blocks over.) Ties, a target equally near both
hands, go to the hand nearer the block. A demonstrated choice earns `bonus` when it agrees with the rule and
`penalty` (negative) when it does not: the human-concordance reward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CrossHandDecision:
    chosen: str  # "left" | "right": what the rule picks
    used: str | None  # the hand the human used, if known
    distances: tuple[float, float, float, float]  # left->block, right->block, left->target, right->target
    reward: float | None  # bonus / penalty against `used`, None when `used` is unknown

    @property
    def agrees(self) -> bool | None:
        return None if self.used is None else self.used == self.chosen


def choose_hand(left_hand, right_hand, block, target) -> tuple[str, tuple[float, float, float, float]]:
    """Apply the rule to 3-D (or planar) positions; returns the chosen hand and the four distances
    (left->block, right->block, left->target, right->target)."""
    lh, rh, b, t = (np.asarray(v, dtype=float) for v in (left_hand, right_hand, block, target))
    d = (
        float(np.linalg.norm(lh - b)),
        float(np.linalg.norm(rh - b)),
        float(np.linalg.norm(lh - t)),
        float(np.linalg.norm(rh - t)),
    )
    if d[2] < d[3]:
        return "left", d
    if d[3] < d[2]:
        return "right", d
    return ("left" if d[0] <= d[1] else "right"), d


def score_choice(
    left_hand, right_hand, block, target, used: str | None, bonus: float = 1.0, penalty: float = -1.0
) -> CrossHandDecision:
    chosen, d = choose_hand(left_hand, right_hand, block, target)
    reward = None if used is None else (bonus if used == chosen else penalty)
    return CrossHandDecision(chosen=chosen, used=used, distances=d, reward=reward)


def agreement_rate(decisions: list[CrossHandDecision]) -> float | None:
    """Fraction of decisions with a known used hand that agree with the rule; None when there are none."""
    known = [d.agrees for d in decisions if d.agrees is not None]
    return None if not known else float(np.mean(known))
