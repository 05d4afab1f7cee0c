"""Scripted human demonstrations: two mocap hands move with minimum-jerk reaches of varied speed, pause,
sometimes regrasp, sometimes pass near other blocks while carrying, and mostly use the hand nearest the block
(human habit), sometimes the hand the cross-hand rule picks. A hand carries a block through a weld constraint
switched on at grasp and off at release (README: "Demonstrator hands"); placements then settle under physics.

`Demonstrator.run()` is a generator advanced once per physics step; it keeps a log (`DemoLog`) of what it did,
from which ground truth is derived (groundtruth.py).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from lerobot_env_gfvla.blocks import SHAPES
from lerobot_env_gfvla.geometry import min_jerk, rot_from_quat, wrap
from lerobot_env_gfvla.plan import HANDS_AT_REST, PlanStep, make_plan
from lerobot_env_gfvla.scene import HAND_PALM_HALF
from lerobot_env_gfvla.sim import BlockWorld

REST = {arm: np.array(pos) for arm, pos in HANDS_AT_REST.items()}
CARRY_Z = 0.21  # block centre height while carrying (clears towers)
P_CROSS = 0.2  # share of steps where the demonstrator follows the cross-hand rule instead of habit
P_REGRASP = 0.15
P_PASS_BY = 0.35


@dataclass
class StepLog:
    step: PlanStep
    grasps: list[float] = field(default_factory=list)  # times the carry weld switched on
    setdowns: list[float] = field(default_factory=list)  # times the block reached its resting pose in hand
    releases: list[float] = field(default_factory=list)  # times the weld switched off
    final_approach: float | None = None  # start of the descent onto the slot
    pass_by: str | None = None  # block passed near on purpose


@dataclass
class DemoLog:
    steps: list[StepLog] = field(default_factory=list)


class Demonstrator:
    def __init__(self, world: BlockWorld, rng: np.random.Generator):
        self.w, self.rng = world, rng
        self.plan = make_plan(world.layout, rng, P_CROSS)
        self.log = DemoLog()
        self.pose = {a: (REST[a] + rng.uniform(-0.02, 0.02, 3), 0.0) for a in ("left", "right")}
        for a in ("left", "right"):
            self.w.set_hand(a, self.pose[a][0], (0.0, 0.0, self.pose[a][1]))

    # -------------------------------------------------------------- motion primitives (per physics step)
    def _hold(self, arm: str, seconds: float) -> Iterator[None]:
        for _ in range(max(1, int(round(seconds / self.w.dt)))):
            self._idle_other(arm)
            yield

    def _idle_other(self, arm: str) -> None:
        other = "right" if arm == "left" else "left"
        p, yaw = self.pose[other]
        t = self.w.time
        wobble = 0.006 * np.array([np.sin(1.3 * t + (arm == "left")), np.sin(0.9 * t), 0.5 * np.sin(1.7 * t)])
        self.w.set_hand(other, p + wobble, (0.0, 0.0, yaw))

    def _reach(
        self, arm: str, pos, yaw: float, speed: float | None = None, min_s: float = 0.35
    ) -> Iterator[None]:
        p0, y0 = self.pose[arm]
        p1 = np.asarray(pos, float)
        speed = speed or self.rng.uniform(0.25, 0.55)
        dyaw = float(wrap(yaw - y0))
        dur = max(min_s, np.linalg.norm(p1 - p0) / speed + abs(dyaw) * 0.25 + 0.15)
        n = max(1, int(round(dur / self.w.dt)))
        for i in range(1, n + 1):
            s = min_jerk(i / n)
            p, y = p0 + s * (p1 - p0), y0 + s * dyaw
            self.w.set_hand(arm, p, (0.0, 0.0, y))
            self._idle_other(arm)
            yield
        self.pose[arm] = (p1, y0 + dyaw)

    def _pause(self, arm: str, lo: float = 0.08, hi: float = 0.45) -> Iterator[None]:
        yield from self._hold(arm, self.rng.uniform(lo, hi))

    # -------------------------------------------------------------- the demonstration
    def run(self) -> Iterator[None]:
        w, rng = self.w, self.rng
        yield from self._hold("left", rng.uniform(0.3, 0.7))
        for step in self.plan:
            arm, b = step.arm, step.block
            sl = StepLog(step)
            self.log.steps.append(sl)
            shape = SHAPES[w.block_shape[b]]
            bp = w.block_pose(b)
            sym = 2 * np.pi / shape.symmetry
            byaw = float(bp.rpy[2])
            hyaw = float(wrap(byaw - np.round(byaw / sym) * sym))  # the hand turns as little as it can
            top = bp.pos[2] + shape.half[2] + HAND_PALM_HALF[2] + 0.001
            yield from self._reach(arm, [bp.pos[0], bp.pos[1], top + rng.uniform(0.06, 0.11)], hyaw)
            yield from self._reach(arm, [bp.pos[0], bp.pos[1], top], hyaw, speed=rng.uniform(0.15, 0.3))
            yield from self._pause(arm, 0.05, 0.25)
            w.attach(arm, b)
            sl.grasps.append(w.time)
            if rng.random() < P_REGRASP:  # lift a little, put it back, let go, take it again
                yield from self._reach(arm, [bp.pos[0], bp.pos[1], top + 0.04], hyaw, speed=0.2)
                yield from self._reach(arm, [bp.pos[0], bp.pos[1], top + 0.002], hyaw, speed=0.15)
                sl.setdowns.append(w.time)
                yield from self._pause(arm, 0.05, 0.15)
                w.detach(arm)
                sl.releases.append(w.time)
                yield from self._pause(arm, 0.2, 0.5)
                w.attach(arm, b)
                sl.grasps.append(w.time)
            # In-hand pose of the block: the hand target at the slot follows from it.
            hp = w.hand_pose(arm)
            bp = w.block_pose(b)
            rel = rot_from_quat(hp.quat).inv().apply(bp.pos - hp.pos)
            rel_yaw = float(wrap(bp.rpy[2] - hp.rpy[2]))
            goal_yaw = step.slot.yaw
            k = np.round((hyaw + rel_yaw - goal_yaw) / sym)
            place_hyaw = float(goal_yaw + k * sym - rel_yaw)
            c, s = np.cos(place_hyaw), np.sin(place_hyaw)
            off = np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1], rel[2]])
            place = np.asarray(step.slot.pos) + [0, 0, 0.002] - off
            lift_z = CARRY_Z - off[2]
            yield from self._reach(arm, [hp.pos[0], hp.pos[1], lift_z], hyaw, speed=rng.uniform(0.25, 0.45))
            others = [
                o
                for o in w.block_ids
                if o != b and w.block_pose(o).pos[2] < 0.035 and o not in {x.block for x in self.plan}
            ]
            others = others or [o for o in w.block_ids if o != b and w.block_pose(o).pos[2] < 0.035]
            if others and rng.random() < P_PASS_BY:  # swing by another block on the way (a T-OO moment)
                o = others[int(rng.integers(len(others)))]
                op = w.block_pose(o).pos
                sl.pass_by = o
                yield from self._reach(
                    arm,
                    [op[0] + rng.uniform(-0.04, 0.04), op[1] + 0.06, 0.15 - off[2]],
                    (hyaw + place_hyaw) / 2,
                )
            yield from self._reach(arm, [place[0], place[1], lift_z], place_hyaw)
            sl.final_approach = w.time
            yield from self._reach(
                arm, [place[0], place[1], place[2] + 0.04], place_hyaw, speed=rng.uniform(0.15, 0.3)
            )
            yield from self._reach(arm, place, place_hyaw, speed=rng.uniform(0.05, 0.1), min_s=0.3)
            sl.setdowns.append(w.time)
            yield from self._pause(arm, 0.15, 0.4)
            w.detach(arm)
            sl.releases.append(w.time)
            yield from self._pause(arm, 0.05, 0.2)
            yield from self._reach(
                arm, [place[0], place[1], place[2] + 0.08], place_hyaw, speed=rng.uniform(0.2, 0.35)
            )
            yield from self._reach(arm, REST[arm] + rng.uniform(-0.03, 0.03, 3), 0.0)
        yield from self._hold("left", 0.8)  # the scene at rest at the end
