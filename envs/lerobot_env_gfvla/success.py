"""Success checks per task, pose errors (6DPE), and grasp/place events (for GSR, PSR, TSR).

Tolerances (documented in envs/README.md):
- `slots` (letters, towers, pose_6d): every block within `pos_tol` (2 cm, 3-D) of its slot centre, yaw within
  `yaw_tol` (10 deg, modulo the shape's symmetry), tilt below 10 deg.
- `location` (shape_*, single_hand_move): the block's centre within 2 cm of the target in x-y, resting on the table
  (centre height within 1 cm), upright; yaw free.
- `next_to`: the long block rests on the table beside the square block: footprint gap between -3 mm and 3 cm, the
  square block moved by at most 2 cm from where it stood.
- `on_top`: the triangle block rests on the cube: x-y within 1.5 cm of the cube's centre, touching it, centre height
  within 1 cm of the cube top + half its height, yaw within 10 deg of the cube's (modulo symmetry).
All of them must hold for `hold_s` (1 s for towers: "standing for 1 s") with no gripper or hand holding a block.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lerobot_env_gfvla.blocks import SHAPES
from lerobot_env_gfvla.geometry import rotation_error, rpy_from_quat, yaw_error
from lerobot_env_gfvla.sim import BlockWorld
from lerobot_env_gfvla.tasks import Layout, Slot

MAX_TILT = np.radians(10.0)


@dataclass
class SlotResult:
    block: str
    ok: bool
    pos_err_m: float
    rot_err_deg: float


def tilt_of(quat) -> float:
    w, x, y, _ = quat
    zz = 1 - 2 * (x * x + y * y)  # z component of the block's z axis
    return float(np.arccos(np.clip(abs(zz), 0, 1)))  # a flipped block counts by its nearest flat face


def footprint(pos, quat, shape: str) -> np.ndarray:
    hx, hy, _ = SHAPES[shape].half
    yaw = rpy_from_quat(quat)[2]
    c, s = np.cos(yaw), np.sin(yaw)
    pts = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return pts @ np.array([[c, s], [-s, c]]) + np.asarray(pos[:2])


def _seg_dist(p, a, b) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0, 1)
    return float(np.linalg.norm(p - (a + t * ab)))


def polygon_gap(p: np.ndarray, q: np.ndarray) -> float:
    """Distance between two convex polygons; when they overlap, minus the penetration along the best axis."""
    sep = -np.inf
    for poly in (p, q):
        for i in range(len(poly)):
            e = poly[(i + 1) % len(poly)] - poly[i]
            n = np.array([-e[1], e[0]]) / np.linalg.norm(e)
            a, b = p @ n, q @ n
            sep = max(sep, b.min() - a.max(), a.min() - b.max())
    if sep <= 0:
        return float(sep)
    return float(
        min(
            min(_seg_dist(v, q[i], q[(i + 1) % len(q)]) for v in p for i in range(len(q))),
            min(_seg_dist(v, p[i], p[(i + 1) % len(p)]) for v in q for i in range(len(p))),
        )
    )


def check_slot(world: BlockWorld, layout: Layout, slot: Slot) -> SlotResult:
    task = layout.task
    pose = world.block_pose(slot.block)
    shape = world.block_shape[slot.block]
    sym = SHAPES[shape].symmetry
    tilt = tilt_of(pose.quat)
    yaw = float(pose.rpy[2])
    if task.check == "location":
        err = float(np.linalg.norm(pose.pos[:2] - slot.pos[:2]))
        ok = err <= task.pos_tol and abs(pose.pos[2] - slot.pos[2]) <= 0.01 and tilt <= MAX_TILT
        return SlotResult(slot.block, ok, err, float("nan"))
    if task.check == "next_to":
        ref = world.block_pose(slot.ref)
        start = next(p for p in layout.placements if p.block.id == slot.ref)
        gap = polygon_gap(
            footprint(pose.pos, pose.quat, shape), footprint(ref.pos, ref.quat, world.block_shape[slot.ref])
        )
        ok = (
            -0.003 <= gap <= 0.03
            and abs(pose.pos[2] - 0.025) <= 0.01
            and tilt <= MAX_TILT
            and np.linalg.norm(ref.pos[:2] - np.asarray(start.pos[:2])) <= 0.02
        )
        err = float(np.linalg.norm(pose.pos - slot.pos))
        return SlotResult(slot.block, ok, err, np.degrees(yaw_error(yaw, slot.yaw, sym)))
    if task.check == "on_top":
        ref = world.block_pose(slot.ref)
        want_z = ref.pos[2] + SHAPES[world.block_shape[slot.ref]].half[2] + SHAPES[shape].half[2]
        xy = float(np.linalg.norm(pose.pos[:2] - ref.pos[:2]))
        yerr = yaw_error(yaw, float(ref.rpy[2]), 2)
        ok = (
            xy <= task.pos_tol
            and abs(pose.pos[2] - want_z) <= 0.01
            and yerr <= task.yaw_tol
            and tilt <= MAX_TILT
            and slot.ref in world.contacts(slot.block)
        )
        return SlotResult(
            slot.block, ok, float(np.linalg.norm(pose.pos - [*ref.pos[:2], want_z])), np.degrees(yerr)
        )
    err = float(np.linalg.norm(pose.pos - slot.pos))
    from lerobot_env_gfvla.geometry import quat_from_rpy

    rerr = rotation_error(pose.quat, quat_from_rpy([0, 0, slot.yaw]), sym)
    ok = err <= task.pos_tol and yaw_error(yaw, slot.yaw, sym) <= task.yaw_tol and tilt <= MAX_TILT
    return SlotResult(slot.block, ok, err, float(np.degrees(rerr)))


def goal_reached(world: BlockWorld, layout: Layout) -> tuple[bool, list[SlotResult]]:
    res = [check_slot(world, layout, s) for s in layout.slots]
    held = (
        any(world.carried.get(a) for a in world.carried)
        if world.agents == "hands"
        else any(world.held_by(s.block) for s in layout.slots)
        or any(f"{a}_gripper" in world.contacts(s.block) for s in layout.slots for a in ("left", "right"))
    )
    return all(r.ok for r in res) and not held, res


@dataclass
class Event:
    t: float
    kind: str  # grasp | place
    arm: str
    object: str
    success: bool | None = None

    def to_dict(self) -> dict:
        return {
            "t": round(self.t, 4),
            "kind": self.kind,
            "arm": self.arm,
            "object": self.object,
            "success": bool(self.success) if self.success is not None else None,
        }


@dataclass
class SuccessTracker:
    """Follows a running episode: holds the goal for hold_s, and logs grasp/place events from what the
    grippers and the physics did (grasp = a closed gripper lifts the block >= 2 cm off its support; place =
    the gripper opens while holding it; the place succeeds when the block then satisfies its slot check, 0.5 s
    later)."""

    world: BlockWorld
    layout: Layout
    held_since: float | None = None
    success: bool = False
    events: list[Event] = field(default_factory=list)
    _closing: dict = field(default_factory=dict)  # arm -> (t, candidate block, its z at closing)
    _holding: dict = field(default_factory=dict)  # arm -> block
    _pending: list = field(default_factory=list)  # (t_due, Event, Slot|None)
    t0: float = field(default=-1.0)  # episode start (sim time); event times are relative to it

    def _nearest_block(self, arm: str) -> str | None:
        tcp = self.world.tcp_pose(arm).pos
        best, bd = None, 0.06
        for b in self.world.block_ids:
            d = np.linalg.norm(self.world.block_pose(b).pos - tcp)
            if d < bd:
                best, bd = b, d
        return best

    def update(self) -> bool:
        w = self.world
        if self.t0 < 0:
            self.t0 = w.time
        t = w.time - self.t0
        if w.agents == "grippers":
            for arm in ("left", "right"):
                closed = w.gripper_command(arm) < 0.5
                if closed and arm not in self._closing and arm not in self._holding:
                    b = self._nearest_block(arm)
                    self._closing[arm] = (t, b, None if b is None else float(w.block_pose(b).pos[2]))
                if closed and arm in self._closing:
                    t0, b, z0 = self._closing[arm]
                    if b is not None and w.held_by(b) == arm and w.block_pose(b).pos[2] > z0 + 0.02:
                        self.events.append(Event(t0, "grasp", arm, b, True))
                        self._holding[arm] = b
                        del self._closing[arm]
                if not closed:
                    if arm in self._closing:
                        t0, b, _ = self._closing.pop(arm)
                        self.events.append(Event(t0, "grasp", arm, b or "", False))
                    if arm in self._holding:
                        b = self._holding.pop(arm)
                        slot = next((s for s in self.layout.slots if s.block == b), None)
                        ev = Event(t, "place", arm, b, None)
                        self.events.append(ev)
                        self._pending.append((t + 0.5, ev, slot))
        for item in list(self._pending):
            due, ev, slot = item
            if t >= due:
                ev.success = bool(slot is not None and check_slot(w, self.layout, slot).ok)
                self._pending.remove(item)
        ok, _ = goal_reached(w, self.layout)
        if ok:
            self.held_since = t if self.held_since is None else self.held_since
            if t - self.held_since >= self.layout.task.hold_s - 1e-9:
                self.success = True
        else:
            self.held_since = None
        return self.success

    def pose_errors(self) -> list[dict]:
        return [
            {
                "object": r.block,
                "pos_err_m": round(float(r.pos_err_m), 5),
                "rot_err_deg": None if not np.isfinite(r.rot_err_deg) else round(float(r.rot_err_deg), 3),
                "ok": bool(r.ok),
            }
            for r in goal_reached(self.world, self.layout)[1]
        ]
