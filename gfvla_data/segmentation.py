"""Segment a demo: frame labels -> interaction primitives -> subtasks.

* A **primitive** is a maximal run of one hand holding one relation with the same object(s): `coupled_motion` or
  `docked` (hand, object), or `e_oo` (hand, manipulated object, background object). T-OO runs are incidental
  contacts (pass-bys) and are dropped as non-essential; so are primitives shorter than `config.min_segment_s`.
* A **subtask** is one manipulated object moved by one hand: from its first Coupled-Motion to the release (end of
  the HO relation) that follows its E-OO. A release without E-OO (putting a block down to regrasp it) does not end
  the subtask when the same hand takes the same block up again; otherwise the subtask ends at that release, with no
  target (the block was moved to a free spot).
Frames are [start_frame, end_frame) throughout; times are start_frame / fps and end_frame / fps.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from gfvla_data.config import EngineConfig
from gfvla_data.interactions import COUPLED_MOTION, DOCKED, E_OO, NONE, RELATION_NAMES, FrameLabels, runs_of
from gfvla_data.tracks import Tracks

SEGMENTS_SCHEMA = "gfvla.segments/1"


@dataclass
class Primitive:
    start_frame: int
    end_frame: int  # exclusive
    hand: str
    relation: str  # coupled_motion | docked | e_oo
    objects: tuple[str, ...]  # (object,) for HO, (manipulated, background) for e_oo

    @property
    def description(self) -> str:
        if self.relation == "e_oo":
            return f"{self.hand}: {self.objects[0]} meets {self.objects[1]} (E-OO)"
        verb = {"coupled_motion": "moves", "docked": "holds still"}[self.relation]
        return f"{self.hand} {verb} {self.objects[0]}"


def subtask_label(hand: str, obj: str, target: str | None) -> str:
    """A subtask's identity for TSA and the frame labels of F1/edit: "hand:object->target"."""
    return f"{hand}:{obj}->{target}"


@dataclass
class Subtask:
    start_frame: int
    end_frame: int  # exclusive
    hand: str
    object: str
    target: str | None  # the background object of its E-OO, None if the block went to a free spot
    primitives: list[int] = field(default_factory=list)  # indices into Segmentation.primitives

    @property
    def label(self) -> str:
        """Identity used by TSA: who moved what where."""
        return subtask_label(self.hand, self.object, self.target)

    def to_dict(self) -> dict:
        return {
            "start_frame": self.start_frame,
            "end_frame": self.end_frame,
            "hand": self.hand,
            "object": self.object,
            "target": self.target,
        }

    @property
    def description(self) -> str:
        where = f"to {self.target}" if self.target else "to a free spot"
        return f"move {self.object.replace('_', ' ')} {where.replace('_', ' ')} with the {self.hand.replace('_', ' ')}"


@dataclass
class Segmentation:
    fps: float
    num_frames: int
    hands: list[str]
    primitives: list[Primitive]
    subtasks: list[Subtask]

    def frame_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """(T, H) int64 arrays: the HO primitive index and the subtask index of each hand per frame (-1 = none)."""
        prim = np.full((self.num_frames, len(self.hands)), -1, dtype=np.int64)
        sub = np.full((self.num_frames, len(self.hands)), -1, dtype=np.int64)
        col = {h: k for k, h in enumerate(self.hands)}
        for i, p in enumerate(self.primitives):
            if p.relation != "e_oo":
                prim[p.start_frame : p.end_frame, col[p.hand]] = i
        for i, s in enumerate(self.subtasks):
            sub[s.start_frame : s.end_frame, col[s.hand]] = i
        return prim, sub

    def time_segments(self) -> list[tuple[float, float, str]]:
        """Subtasks as (start_s, end_s, label) for TSA."""
        return [(s.start_frame / self.fps, s.end_frame / self.fps, s.label) for s in self.subtasks]

    def to_dict(self) -> dict:
        return {
            "schema": SEGMENTS_SCHEMA,
            "fps": self.fps,
            "num_frames": self.num_frames,
            "primitives": [
                dict(asdict(p), objects=list(p.objects), description=p.description) for p in self.primitives
            ],
            "subtasks": [dict(asdict(s), label=s.label, description=s.description) for s in self.subtasks],
        }


def _runs_of(keys: np.ndarray) -> list[tuple[int, int, int]]:
    """(start, end, key) runs of equal consecutive keys; keys < 0 (no relation) skipped."""
    return [r for r in runs_of(keys) if r[2] >= 0]


def segment(labels: FrameLabels, tracks: Tracks, config: EngineConfig) -> Segmentation:
    names = tracks.names
    obj_name = [names[o] for o in labels.objects]
    hand_names = [names[h] for h in labels.hands]
    min_len = int(np.ceil(config.min_segment_s * tracks.fps - 1e-9))
    primitives: list[Primitive] = []
    subtasks: list[Subtask] = []
    o_count = len(labels.objects)

    for k, hand in enumerate(hand_names):
        ho_key = np.where(
            labels.ho_relation[:, k] != NONE,
            labels.ho_relation[:, k].astype(np.int64) * 4096 + labels.ho_object[:, k],
            -1,
        )
        eoo = labels.oo_relation[:, k] == E_OO
        # Online an approach is E-OO before it is known to end in a placement (a pass-by comes close too):
        # a subtask's target is the E-OO partner of its Docked frames, where the block was put down.
        placed = eoo & (labels.ho_relation[:, k] == DOCKED) if config.online else eoo
        oo_key = np.where(eoo, labels.ho_object[:, k].astype(np.int64) * 4096 + labels.oo_object[:, k], -1)
        hand_prims: list[tuple[int, Primitive]] = []
        for s, e, key in _runs_of(ho_key):
            if e - s >= min_len:
                hand_prims.append(
                    (s, Primitive(s, e, hand, RELATION_NAMES[key // 4096], (obj_name[key % 4096],)))
                )
        for s, e, key in _runs_of(oo_key):
            if e - s >= min_len:
                hand_prims.append(
                    (s, Primitive(s, e, hand, "e_oo", (obj_name[key // 4096], obj_name[key % 4096])))
                )
        hand_prims.sort(key=lambda x: (x[0], x[1].relation == "e_oo"))
        base = len(primitives)
        primitives.extend(p for _, p in hand_prims)

        # HO spans: maximal runs of any HO relation with one object (Coupled-Motion then Docked).
        span_key = np.where(labels.ho_relation[:, k] != NONE, labels.ho_object[:, k].astype(np.int64), -1)
        spans = [(s, e, m) for s, e, m in _runs_of(span_key) if e - s >= min_len]
        current: Subtask | None = None
        for i, (s, e, m) in enumerate(spans):
            if current is None or current.object != obj_name[m]:
                if current is not None:
                    subtasks.append(current)
                current = Subtask(s, e, hand, obj_name[m], None)
            current.end_frame = e
            targets = labels.oo_object[s:e, k][placed[s:e]]
            if len(targets):
                current.target = obj_name[int(np.bincount(targets, minlength=o_count).argmax())]
            nxt = spans[i + 1] if i + 1 < len(spans) else None
            if current.target is not None or nxt is None or nxt[2] != m:
                subtasks.append(current)
                current = None
        if current is not None:
            subtasks.append(current)
        for sub in subtasks:
            if sub.hand == hand:
                sub.primitives = [
                    base + j
                    for j, (_, p) in enumerate(hand_prims)
                    if p.start_frame >= sub.start_frame and p.end_frame <= sub.end_frame
                ]

    if config.online:
        # The plan is made once the demonstration is over, from the online labels: a target that a hand takes
        # up later was a block waiting to be used, not what the placement was made against (offline the
        # labels themselves say so: `eoo_partner_stays`).
        moved_after = np.full(o_count, -1, dtype=np.int64)
        for k in range(len(hand_names)):
            frames = np.flatnonzero(labels.ho_relation[:, k] == COUPLED_MOTION)
            if len(frames):
                np.maximum.at(moved_after, labels.ho_object[frames, k].astype(np.int64), frames)
        slot = {name: i for i, name in enumerate(obj_name)}
        for sub in subtasks:
            if sub.target is not None and moved_after[slot[sub.target]] >= sub.end_frame:
                sub.target = None
    subtasks.sort(key=lambda s: (s.start_frame, s.hand))
    return Segmentation(
        fps=float(tracks.fps),
        num_frames=tracks.num_frames,
        hands=hand_names,
        primitives=primitives,
        subtasks=subtasks,
    )
