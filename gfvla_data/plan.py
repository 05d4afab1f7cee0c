"""A deterministic chain-of-thought planner: segments -> behaviour tree in the paper's JSON shape.

Each subtask becomes a `PickObjDual` then a `PlaceObjDual` node; subtasks of the two hands that overlap in
time share their nodes (both `param` sides filled), unless they move the same object: a handover (one hand
lets a block go, the other takes it up) is two sequential steps, and their `reason` says who hands what to
whom. Every node carries `param`, a `reason` citing the information measures that support it, and a `verify`
condition that can be checked on the scene afterwards. A `final_analysis` summarises order, hands and the
cross-hand rule. JSON (`gfvla.plan/1`):

    {"schema": "gfvla.plan/1", "task": "...", "steps": [{"node": "PickObjDual", "param": {"left": "blue_cube",
     "right": null}, "reason": "...", "verify": "..."}, {"node": "PlaceObjDual", "param": {"left": {"object":
     "blue_cube", "target": "green_cuboid", "pose": [x, y, z, roll, pitch, yaw], "relative": {"to":
     "green_cuboid", "offset": [dx, dy, dz, dyaw], "ref_yaw": yaw}}, "right": null}, ...}],
     "final_analysis": "..."}

`pose` is the absolute table-frame pose the block came to rest at. `relative` (present when the block was
placed against a partner that stays put: one placed before it or never moved) is the same pose in the
partner's yaw frame, so the plan transfers to a layout where the partner stands elsewhere; absolute tasks use
`pose`. `ref_yaw` is the partner's yaw when the offset was taken: a symmetric block's yaw is known only up to
its symmetry, so an executor turns the partner's yaw it observes to the equivalent nearest `ref_yaw` before
applying the offset.

`Plan.to_paper_json()` gives the paper's list form, ending in `{"Final Analysis": "..."}`. An LLM planner must
produce the same shape (`Plan.from_dict` checks it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gfvla_data.crosshand import CrossHandDecision, score_choice
from gfvla_data.errors import GfvlaError
from gfvla_data.features import InfoFeatures
from gfvla_data.segmentation import Segmentation, Subtask
from gfvla_data.tracks import Tracks

PLAN_SCHEMA = "gfvla.plan/1"
NODES = ("PickObjDual", "PlaceObjDual")


def _side(hand: str) -> str:
    """'left_hand' / 'left_gripper' -> 'left'."""
    return "left" if hand.startswith("left") else "right"


@dataclass
class PlanStep:
    node: str
    param: dict  # {"left": ..., "right": ...}
    reason: str
    verify: str
    subtasks: list[int] = field(default_factory=list)  # indices into Segmentation.subtasks

    def keys(self) -> list[tuple[str, str, str]]:
        """(node, side, object) per filled side: the identity PC and OA compare."""
        out = []
        for side in ("left", "right"):
            v = self.param.get(side)
            if v is not None:
                out.append((self.node, side, v["object"] if isinstance(v, dict) else v))
        return out

    def to_dict(self) -> dict:
        return {"node": self.node, "param": self.param, "reason": self.reason, "verify": self.verify}


@dataclass
class Plan:
    task: str
    steps: list[PlanStep]
    final_analysis: str
    cross_hand: list[CrossHandDecision] = field(default_factory=list)

    def step_keys(self) -> list[tuple[str, str, str]]:
        return [k for s in self.steps for k in s.keys()]

    def to_dict(self) -> dict:
        return {
            "schema": PLAN_SCHEMA,
            "task": self.task,
            "steps": [s.to_dict() for s in self.steps],
            "final_analysis": self.final_analysis,
        }

    def to_paper_json(self) -> list[dict]:
        return [s.to_dict() for s in self.steps] + [{"Final Analysis": self.final_analysis}]

    @classmethod
    def from_dict(cls, d: dict, where: str = "plan") -> Plan:
        if d.get("schema") != PLAN_SCHEMA:
            raise GfvlaError(f"{where}: schema {d.get('schema')!r} is not {PLAN_SCHEMA!r}")
        steps = []
        for i, s in enumerate(d.get("steps", [])):
            missing = [k for k in ("node", "param", "reason", "verify") if k not in s]
            if missing:
                raise GfvlaError(
                    f"{where}: step {i} lacks {missing}; every node needs node, param, reason, verify"
                )
            if not isinstance(s["param"], dict) or set(s["param"]) - {"left", "right"}:
                raise GfvlaError(f"{where}: step {i} param must be {{'left': ..., 'right': ...}}")
            steps.append(PlanStep(s["node"], s["param"], s["reason"], s["verify"]))
        return cls(task=d.get("task", ""), steps=steps, final_analysis=d.get("final_analysis", ""))


def _groups(subtasks: list[Subtask]) -> list[list[int]]:
    """Subtask indices grouped into dual steps: a left and a right subtask overlapping in time go together,
    unless they move the same object (a handover is two sequential steps: a dual step never holds one object twice)."""
    groups: list[list[int]] = []
    used: set[int] = set()
    for i, s in enumerate(subtasks):
        if i in used:
            continue
        group = [i]
        used.add(i)
        for j in range(i + 1, len(subtasks)):
            o = subtasks[j]
            if j in used or _side(o.hand) == _side(s.hand) or o.object == s.object:
                continue
            if o.start_frame < s.end_frame and s.start_frame < o.end_frame:
                group.append(j)
                used.add(j)
                break
        groups.append(group)
    return groups


HANDOVER_GAP_S = 2.0
"""A block that the other hand takes up within this long after one hand let it go was handed over."""


def _handover(subtasks: list[Subtask], i: int, fps: float) -> tuple[Subtask | None, Subtask | None]:
    """(the subtask that handed subtask i's object to it, the one it hands the object on to), None where none:
    the previous / next subtask moving the same object is by the other hand, within `HANDOVER_GAP_S`."""
    s = subtasks[i]
    same = [o for o in subtasks if o is not s and o.object == s.object]
    before = [o for o in same if o.start_frame < s.start_frame]
    after = [o for o in same if o.start_frame > s.start_frame]
    giver = max(before, key=lambda o: o.start_frame, default=None)
    taker = min(after, key=lambda o: o.start_frame, default=None)
    gap = HANDOVER_GAP_S * fps
    if giver is not None and (_side(giver.hand) == _side(s.hand) or s.start_frame - giver.end_frame > gap):
        giver = None
    if taker is not None and (_side(taker.hand) == _side(s.hand) or taker.start_frame - s.end_frame > gap):
        taker = None
    return giver, taker


def relative_offset(obj_pose, ref_pose) -> list[float]:
    """[dx, dy, dz, dyaw] of an object pose (x, y, z, roll, pitch, yaw) in the yaw frame of a reference pose:
    what a relative placement stores, so the same relation can be rebuilt around the reference in another layout."""
    ryaw = float(ref_pose[5])
    c, s = np.cos(ryaw), np.sin(ryaw)
    d = np.asarray(obj_pose[:3], dtype=float) - np.asarray(ref_pose[:3], dtype=float)
    dyaw = (float(obj_pose[5]) - ryaw + np.pi) % (2 * np.pi) - np.pi
    return [
        round(float(c * d[0] + s * d[1]), 4),
        round(float(-s * d[0] + c * d[1]), 4),
        round(float(d[2]), 4),
        round(dyaw, 4),
    ]


def _relative_reference(subtasks: list[Subtask], i: int) -> str | None:
    """The block subtask i's placement is stated against: its E-OO partner, provided no later subtask moves
    that partner (a block still waiting to be placed is no reference; one already placed, or never moved, is)."""
    s = subtasks[i]
    if not s.target:
        return None
    if any(o.object == s.target and o.start_frame >= s.start_frame for j, o in enumerate(subtasks) if j != i):
        return None
    return s.target


def step_keys_for(subtasks: list[Subtask]) -> list[tuple[str, str, str]]:
    """The (node, side, object) keys the planner emits for these subtasks, in order (for ground-truth plans)."""
    keys = []
    for group in _groups(subtasks):
        for node in NODES:
            members = sorted(group, key=lambda i: _side(subtasks[i].hand) != "left")
            keys.extend((node, _side(subtasks[i].hand), subtasks[i].object) for i in members)
    return keys


def make_plan(
    tracks: Tracks,
    features: InfoFeatures,
    segmentation: Segmentation,
    instruction: str = "",
    mi_threshold: float = 0.05,
    oo_distance_m: float = 0.2,
) -> Plan:
    names = tracks.names
    idx = {n: i for i, n in enumerate(names)}
    hand_slot = {names[h]: k for k, h in enumerate(features.hands)}
    obj_slot = {names[o]: k for k, o in enumerate(features.objects)}
    fps = segmentation.fps
    subtasks = segmentation.subtasks
    steps: list[PlanStep] = []
    decisions: list[CrossHandDecision] = []

    # last_valid[t, e]: the latest frame <= t where entity e was seen (-1: not yet), so a pose is one lookup.
    frames = np.arange(tracks.valid.shape[0])[:, None]
    last_valid = np.maximum.accumulate(np.where(tracks.valid, frames, -1), axis=0)

    def pose_at(name: str, frame: int) -> list[float] | None:
        j = idx[name]
        f = int(last_valid[min(frame, len(last_valid) - 1), j]) if frame >= 0 and len(last_valid) else -1
        if f < 0:
            return None
        return [round(float(v), 4) for v in (*tracks.position[f, j], *tracks.orientation[f, j])]

    def rest_pose(name: str, end: int, until: int) -> list[float] | None:
        """Where `name` rests after a placement released at frame `end`: its first observation in [end, until)
        (until its next move). A camera above the table loses a block's marker while the hand covers it during
        the descent and release and sees it again once the hand leaves; the last observation before `end` is
        then the block still in the air. Never seen again before it moves: the last observation before `end`."""
        j = idx[name]
        seen = np.flatnonzero(tracks.valid[end:until, j])
        if len(seen) == 0:
            return pose_at(name, end)
        f = end + seen[0]
        return [round(float(v), 4) for v in (*tracks.position[f, j], *tracks.orientation[f, j])]

    for group in _groups(subtasks):
        pick = {"left": None, "right": None}
        place = {"left": None, "right": None}
        pick_reasons, place_reasons, pick_verify, place_verify = [], [], [], []
        for i in group:
            s = subtasks[i]
            side = _side(s.hand)
            h, o = hand_slot[s.hand], obj_slot[s.object]
            span = slice(s.start_frame, s.end_frame)
            peak = (
                float(np.nanmax(features.ho_mi[span, h, o])) if s.end_frame > s.start_frame else float("nan")
            )
            d0 = float(features.ho_distance[s.start_frame, h, o])
            end = max(s.end_frame - 1, s.start_frame)
            moved_again = [
                t.start_frame for t in subtasks if t.object == s.object and t.start_frame > s.start_frame
            ]
            final = rest_pose(s.object, end, min(moved_again, default=tracks.num_frames))
            pick[side] = s.object
            place[side] = {"object": s.object, "target": s.target, "pose": final}
            ref = _relative_reference(subtasks, i)
            ref_pose = pose_at(ref, end) if ref else None
            if final and ref_pose:
                place[side]["relative"] = {
                    "to": ref,
                    "offset": relative_offset(final, ref_pose),
                    "ref_yaw": round(float(ref_pose[5]), 4),
                }
            pick_reasons.append(
                f"{s.hand} and {s.object} start moving together at {s.start_frame / fps:.2f} s "
                f"(mutual information up to {peak:.2f} nats > {mi_threshold}, {d0:.2f} m apart): "
                "Coupled-Motion"
            )
            pick_verify.append(f"{s.object} is held by the {side} gripper and lifts with it")
            giver, taker = _handover(subtasks, i, fps)
            if giver is not None:
                pick_reasons[-1] += (
                    f"; the {side} hand takes {s.object} over from the {_side(giver.hand)} hand, "
                    f"which let it go at {giver.end_frame / fps:.2f} s (a handover: two steps)"
                )
            if taker is not None and not s.target:
                place_reasons.append(
                    f"{s.object} is handed over: the {side} hand brings it to the handover point and lets go "
                    "at "
                    f"{s.end_frame / fps:.2f} s; the {_side(taker.hand)} hand takes it up at "
                    f"{taker.start_frame / fps:.2f} s in the next step"
                )
                place_verify.append(
                    f"{s.object} rests at the handover pose within 2 cm (or is held by the "
                    f"{_side(taker.hand)} gripper) and the {side} gripper is open"
                )
            elif s.target:
                dist = float(features.oo_distance[end, o, obj_slot[s.target]])
                place_reasons.append(
                    f"{s.object} comes to rest {dist:.2f} m from {s.target} (E-OO within {oo_distance_m} m) "
                    "and "
                    f"is released at {s.end_frame / fps:.2f} s"
                )
                place_verify.append(
                    f"{s.object} rests within {oo_distance_m} m of {s.target} and the {side} "
                    "gripper is open and away"
                )
            else:
                place_reasons.append(
                    f"{s.object} is set down at a free spot and released at {s.end_frame / fps:.2f} s"
                )
                place_verify.append(
                    f"{s.object} rests at the recorded pose within 2 cm and the {side} gripper is open"
                )
            # Cross-hand rule at the subtask start, against the hand the human used.
            lh = next((n for n in hand_slot if n.startswith("left")), None)
            rh = next((n for n in hand_slot if n.startswith("right")), None)
            target_pos = final[:3] if final else None
            obj_pos = pose_at(s.object, s.start_frame)
            if lh and rh and target_pos and obj_pos:
                lp, rp = pose_at(lh, s.start_frame), pose_at(rh, s.start_frame)
                if lp and rp:
                    decisions.append(score_choice(lp[:3], rp[:3], obj_pos[:3], target_pos, used=side))
        steps.append(
            PlanStep("PickObjDual", pick, "; ".join(pick_reasons), "; ".join(pick_verify), list(group))
        )
        steps.append(
            PlanStep("PlaceObjDual", place, "; ".join(place_reasons), "; ".join(place_verify), list(group))
        )

    moved = [f"{s.object} ({_side(s.hand)})" for s in subtasks]
    known = [d.agrees for d in decisions if d.agrees is not None]
    analysis = (
        f"{len(subtasks)} subtask(s) in {len(steps) // 2} step pair(s): "
        + (", ".join(moved) if moved else "nothing moved")
        + ". Order follows the first Coupled-Motion of each block; T-OO contacts were treated as incidental. "
        # Counts, not a rate: "0 %" over one subtask reads as a failure when it only says which hand moved the block.
        + (
            f"Cross-hand rule (the hand nearer the target fetches): the demonstrator used the rule's hand "
            f"in {sum(known)} of {len(known)} subtask(s)."
            if known
            else "Cross-hand rule not applicable (one hand tracked)."
        )
    )
    return Plan(task=instruction, steps=steps, final_analysis=analysis, cross_hand=decisions)
