"""Score an `Analysis` against ground truth with the paper's metrics (GRA, TSA, PC, OA) and MS-TCN's F1/edit."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from gfvla_data import metrics
from gfvla_data.pipeline import Analysis
from gfvla_data.scene_graph import SceneGraph
from gfvla_data.segmentation import subtask_label

BACKGROUND = "background"


@dataclass
class EngineScores:
    gra: float  # with the half-window time tolerance
    gra_exact: float  # frame-exact
    tsa: float
    f1_10: float
    f1_25: float
    f1_50: float
    edit: float
    pc: float | None
    oa: float | None

    def to_dict(self) -> dict:
        return asdict(self)


def subtask_frame_labels(subtasks: list[dict], hands: list[str], num_frames: int) -> dict[str, list[str]]:
    """Per hand, a frame label sequence: the subtask label ("hand:object->target") or background."""
    out = {h: [BACKGROUND] * num_frames for h in hands}
    for s in subtasks:
        for f in range(s["start_frame"], min(s["end_frame"], num_frames)):
            out[s["hand"]][f] = subtask_label(s["hand"], s["object"], s["target"])
    return out


def compare(
    pred_graphs: list[SceneGraph],
    pred_subtasks: list[dict],
    pred_plan: list[tuple[str, str, str]],
    truth_graphs: list[SceneGraph],
    truth_subtasks: list[dict],
    truth_plan: list[tuple[str, str, str]] | None,
    fps: float,
    num_frames: int,
    hands: list[str],
    gra_tolerance_frames: int,
) -> EngineScores:
    """Scores of predicted graphs, subtasks (dicts with start_frame, end_frame (exclusive), hand, object,
    target) and plan step keys (node, side, object) against the same for the truth; PC/OA are None without a
    truth plan."""
    gra = metrics.graph_accuracy(pred_graphs, truth_graphs, time_tol_frames=gra_tolerance_frames)
    gra_exact = metrics.graph_accuracy(pred_graphs, truth_graphs)

    def segments(subs):
        return [
            (s["start_frame"] / fps, s["end_frame"] / fps, subtask_label(s["hand"], s["object"], s["target"]))
            for s in subs
        ]

    tsa = metrics.temporal_segmentation_accuracy(segments(pred_subtasks), segments(truth_subtasks)).tsa
    pred_lab = subtask_frame_labels(pred_subtasks, hands, num_frames)
    true_lab = subtask_frame_labels(truth_subtasks, hands, num_frames)
    videos = [(pred_lab[h], true_lab[h]) for h in hands]
    f1 = metrics.f1_scores_over_videos(videos, background=(BACKGROUND,))
    edit = float(np.mean([metrics.edit_score(p, t, background=(BACKGROUND,)) for p, t in videos]))
    pc = oa = None
    if truth_plan:
        pc = metrics.plan_coverage(pred_plan, list(truth_plan))
        oa = metrics.ordering_accuracy(pred_plan, list(truth_plan))
    return EngineScores(
        gra=gra,
        gra_exact=gra_exact,
        tsa=tsa,
        f1_10=f1[0.10],
        f1_25=f1[0.25],
        f1_50=f1[0.50],
        edit=edit,
        pc=pc,
        oa=oa,
    )


def evaluate(
    analysis: Analysis,
    truth_graphs: list[SceneGraph],
    truth_subtasks: list[dict],
    truth_plan: list[tuple[str, str, str]] | None = None,
) -> EngineScores:
    """`truth_subtasks`: dicts with start_frame, end_frame (exclusive), hand, object, target; `truth_plan`:
    step keys (node, side, object), e.g. `plan.step_keys_for(truth subtasks)`. GRA forgives half a window."""
    seg = analysis.segmentation
    return compare(
        analysis.graphs,
        [s.to_dict() for s in seg.subtasks],
        analysis.plan.step_keys(),
        truth_graphs,
        truth_subtasks,
        truth_plan,
        analysis.tracks.fps,
        analysis.tracks.num_frames,
        seg.hands,
        analysis.features.window // 2,
    )


# ------------------------------------------------------------------------------------------------------------
# Where frame-exact errors are: per-transition boundary shifts.


def _actor_states(graphs: Sequence[SceneGraph]) -> tuple[list[int], dict[str, list[tuple[str, str] | None]]]:
    """Frames (sorted frame_index) and, per actor (the source of an edge: a hand for HO edges, the manipulated
    object for OO edges), its state per frame: (relation, target) or None. An actor with two edges of one
    layer at once (never produced by the engine) keeps the first in edge order."""
    by_frame = sorted(graphs, key=lambda g: g.frame_index)
    frames = [g.frame_index for g in by_frame]
    states: dict[str, list[tuple[str, str] | None]] = {}
    for t, g in enumerate(by_frame):
        for e in g.edges:
            layer = "oo" if e.relation in ("e_oo", "t_oo") else "ho"
            col = states.setdefault(f"{layer}:{e.source}", [None] * len(by_frame))
            if col[t] is None:
                col[t] = (e.relation, e.target)
    return frames, states


def _transitions(frames: list[int], col: list[tuple[str, str] | None]) -> list[tuple[int, str, tuple]]:
    """(frame_index, kind "from->to" by relation, full key with targets) for every change of an actor's state."""
    out = []
    for t in range(1, len(col)):
        a, b = col[t - 1], col[t]
        if a != b:
            kind = f"{a[0] if a else 'none'}->{b[0] if b else 'none'}"
            out.append((frames[t], kind, (a, b)))
    return out


@dataclass
class TransitionShifts:
    """Signed shifts (predicted frame - true frame; positive = late) of one kind of transition."""

    kind: str  # e.g. "ho:coupled_motion->docked"
    shifts: list[int] = field(default_factory=list)
    missed: int = (
        0  # true transitions with no predicted one of the same kind and objects within the search range
    )

    @property
    def median(self) -> float | None:
        return float(np.median(self.shifts)) if self.shifts else None

    @property
    def p90_abs(self) -> float | None:
        return float(np.percentile(np.abs(self.shifts), 90)) if self.shifts else None

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "count": len(self.shifts),
            "missed": self.missed,
            "median": self.median,
            "p90_abs": self.p90_abs,
        }


def boundary_shifts(
    pred_graphs: Sequence[SceneGraph], truth_graphs: Sequence[SceneGraph], max_shift_frames: int
) -> dict[str, TransitionShifts]:
    """Per kind of transition ("ho:none->coupled_motion", "oo:e_oo->none", ...), how far each true transition
    of an actor's relation lies from the nearest predicted transition of the same actor with the same from-
    and to- state (relations and objects), searched within +-`max_shift_frames`. Unmatched ones count as missed."""
    frames_t, truth = _actor_states(truth_graphs)
    frames_p, pred = _actor_states(pred_graphs)
    out: dict[str, TransitionShifts] = {}
    for actor, col in truth.items():
        layer = actor.split(":", 1)[0]
        predicted = _transitions(frames_p, pred[actor]) if actor in pred else []
        for frame, kind, key in _transitions(frames_t, col):
            entry = out.setdefault(f"{layer}:{kind}", TransitionShifts(f"{layer}:{kind}"))
            near = [f - frame for f, _, k in predicted if k == key and abs(f - frame) <= max_shift_frames]
            if near:
                entry.shifts.append(min(near, key=lambda d: (abs(d), d)))
            else:
                entry.missed += 1
    return dict(sorted(out.items()))


def merge_shifts(many: Sequence[dict[str, TransitionShifts]]) -> dict[str, TransitionShifts]:
    """Pool the shifts of several demos kind by kind."""
    out: dict[str, TransitionShifts] = {}
    for d in many:
        for kind, ts in d.items():
            entry = out.setdefault(kind, TransitionShifts(kind))
            entry.shifts.extend(ts.shifts)
            entry.missed += ts.missed
    return dict(sorted(out.items()))


def shift_summary(shifts: dict[str, TransitionShifts]) -> dict[str, dict]:
    """JSON-ready per-kind figures (count, missed, median, p90_abs)."""
    return {kind: ts.to_dict() for kind, ts in shifts.items()}


def format_shift_table(shifts: dict[str, TransitionShifts]) -> str:
    """A small text table: per kind of transition, count, missed, median shift and 90th percentile |shift|."""
    head = f"{'transition':34s}{'count':>7s}{'missed':>8s}{'median':>8s}{'p90|d|':>8s}  (frames; + = late)"
    lines = [head, "-" * len(head)]

    def fmt(v):
        return f"{v:8.1f}" if v is not None else f"{'-':>8s}"

    for ts in shifts.values():
        lines.append(f"{ts.kind:34s}{len(ts.shifts):7d}{ts.missed:8d}{fmt(ts.median)}{fmt(ts.p90_abs)}")
    return "\n".join(lines)
