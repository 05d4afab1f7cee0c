"""Ground truth of a demonstration from what the script and the physics did: per-frame relations (scene
graphs), subtask segments, the plan and the hand used per step. The rules (also in envs/README.md):

- coupled_motion hand -> block: from each grasp (carry weld on) until that carry's set-down (block at rest pose).
- docked hand -> block: from set-down until the hand has let go and is more than 0.15 m (centre distance) from the
  block, or grasps it again (regrasp).
- e_oo block -> other: one partner per placement, the block the placement relates to (the slot's reference block:
  the one below, or the previously placed block of a letter), if it is within 0.2 m at set-down: from the start of
  the last stretch within 0.2 m before set-down (not before the last grasp) until the docked relation ends. A
  block placed at an absolute spot (the first block of a letter or tower) has none.
- t_oo block -> other: while the hand holds the block (coupled_motion or docked) and it is not in its e_oo stretch,
  the nearest other block (centre distance) if it is within 0.2 m (incidental pass-bys, and a block set down at an
  absolute spot near another one), as `gfvla_reproduce.synthetic` defines it.
A scene graph relates a manipulated block to at most one other block per frame (the paper's OO relation is
with the nearest object; `gfvla_reproduce.synthetic` writes its truth the same way), so neither rule lists
several blocks at once.
- segments: one per plan step, from the first coupled_motion frame to the frame after the final release.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gfvla_data.scene_graph import RELATIONS, Edge, Node, SceneGraph
from lerobot_env_gfvla.demonstrator import DemoLog

DOCK_LEAVE_M = 0.15
OO_NEAR_M = 0.2


@dataclass
class FrameLog:
    """What was recorded per frame (T frames, E entities in `entities` order: hands first, then blocks)."""

    times: np.ndarray  # (T,) seconds since the demo start
    entities: list[tuple[str, str, str]]  # (id, kind, label)
    position: np.ndarray  # (T, E, 3)
    orientation: np.ndarray  # (T, E, 3) roll pitch yaw
    contacts_final: dict[str, set[str]]  # block -> blocks it touches at the end of the demo


def _frame_at(times: np.ndarray, t: float) -> int:
    return int(min(np.searchsorted(times, t - 1e-9), len(times)))


def relations(log: DemoLog, fl: FrameLog) -> tuple[list[set[tuple[str, str, str]]], list[dict]]:
    """Per-frame edge sets and the segment list."""
    t_count = len(fl.times)
    idx = {e[0]: i for i, e in enumerate(fl.entities)}
    edges: list[set[tuple[str, str, str]]] = [set() for _ in range(t_count)]
    blocks = [e[0] for e in fl.entities if e[1] == "object"]
    segments = []

    def dist(a: str, b: str) -> np.ndarray:
        return np.linalg.norm(fl.position[:, idx[a]] - fl.position[:, idx[b]], axis=1)

    for sl in log.steps:
        hand, b = f"{sl.step.arm}_hand", sl.step.block
        if not sl.grasps or not sl.setdowns:
            continue
        g = [_frame_at(fl.times, x) for x in sl.grasps]
        sdn = [_frame_at(fl.times, x) for x in sl.setdowns]
        rel = [_frame_at(fl.times, x) for x in sl.releases]
        d_hand = dist(hand, b)
        coupled = np.zeros(t_count, bool)
        docked = np.zeros(t_count, bool)
        for i, g0 in enumerate(g):
            s0 = sdn[i] if i < len(sdn) else t_count
            coupled[g0:s0] = True
            if i < len(sdn):
                r0 = rel[i] if i < len(rel) else t_count
                nxt = g[i + 1] if i + 1 < len(g) else t_count
                leave = r0
                while leave < t_count and d_hand[leave] <= DOCK_LEAVE_M:
                    leave += 1
                docked[s0 : min(nxt, max(leave, r0))] = True
        dock_end = int(np.flatnonzero(docked)[-1]) + 1 if docked.any() else sdn[-1]
        final_set = sdn[-1]
        ref = sl.step.slot.ref
        e_oo: tuple[str, int, int] | None = None
        if ref and ref != b and final_set < t_count and dist(b, ref)[final_set] <= OO_NEAR_M:
            d = dist(b, ref)
            start = final_set
            while start - 1 >= g[-1] and d[start - 1] <= OO_NEAR_M:
                start -= 1
            e_oo = (ref, start, dock_end)
        for k in np.flatnonzero(coupled):
            edges[k].add((hand, b, "coupled_motion"))
        for k in np.flatnonzero(docked):
            edges[k].add((hand, b, "docked"))
        if e_oo is not None:
            for k in range(e_oo[1], e_oo[2]):
                edges[k].add((b, e_oo[0], "e_oo"))
        others = [o for o in blocks if o != b]
        if others:
            d_all = np.stack([dist(b, o) for o in others], axis=1)  # (T, blocks - 1)
            nearest = np.argmin(d_all, axis=1)
            for k in np.flatnonzero(coupled | docked):
                if e_oo is not None and e_oo[1] <= k < e_oo[2]:
                    continue
                if d_all[k, nearest[k]] <= OO_NEAR_M:
                    edges[k].add((b, others[nearest[k]], "t_oo"))
        start = g[0]
        # A subtask ends where its HO relation ends: the hand has let go and left reach (the paper's "Docked
        # ends when the hand leaves"), which is also what a tracker can observe.
        end = min(t_count, dock_end)
        seq = []
        for k in range(start, end):
            for s, tgt, r in sorted(edges[k], key=lambda e: (RELATIONS.index(e[2]), e)):
                if (s == b or tgt == b) and r not in seq:
                    seq.append(r)
        segments.append(
            {
                "start_frame": int(start),
                "end_frame": int(end),
                "hand": hand,
                "object": b,
                "target": sl.step.slot.ref,
                "relation_sequence": seq,
            }
        )
    return edges, segments


def scene_graphs(fl: FrameLog, edges: list[set[tuple[str, str, str]]]) -> list[SceneGraph]:
    out = []
    for k in range(len(fl.times)):
        nodes = [
            Node(eid, kind, label, tuple(float(v) for v in (*fl.position[k, i], *fl.orientation[k, i])))
            for i, (eid, kind, label) in enumerate(fl.entities)
        ]
        out.append(
            SceneGraph(k, float(fl.times[k]), nodes, [Edge(s, t, r) for (s, t, r) in sorted(edges[k])])
        )
    return out


def hands_json(log: DemoLog) -> dict:
    return {
        "schema": "gfvla.hands/1",
        "steps": [
            {
                "step": i,
                "object": sl.step.block,
                "hand": f"{sl.step.arm}_hand",
                "habit_hand": f"{sl.step.habit_arm}_hand",
                "cross_hand_rule": f"{sl.step.cross_arm}_hand",
                "regrasp": len(sl.grasps) > 1,
                "pass_by": sl.pass_by,
            }
            for i, sl in enumerate(log.steps)
        ],
    }
