"""Score an `Analysis` against ground truth with the paper's metrics (GRA, TSA, PC, OA) and MS-TCN's F1/edit."""

from __future__ import annotations

from dataclasses import asdict, dataclass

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


def compare(pred_graphs: list[SceneGraph], pred_subtasks: list[dict], pred_plan: list[tuple[str, str, str]],
            truth_graphs: list[SceneGraph], truth_subtasks: list[dict], truth_plan: list[tuple[str, str, str]] | None,
            fps: float, num_frames: int, hands: list[str], gra_tolerance_frames: int) -> EngineScores:
    """Scores of predicted graphs, subtasks (dicts with start_frame, end_frame (exclusive), hand, object, target)
    and plan step keys (node, side, object) against the same for the truth; PC/OA are None without a truth plan."""
    gra = metrics.graph_accuracy(pred_graphs, truth_graphs, time_tol_frames=gra_tolerance_frames)
    gra_exact = metrics.graph_accuracy(pred_graphs, truth_graphs)
    segments = lambda subs: [(s["start_frame"] / fps, s["end_frame"] / fps,
                              subtask_label(s["hand"], s["object"], s["target"])) for s in subs]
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
    return EngineScores(gra=gra, gra_exact=gra_exact, tsa=tsa, f1_10=f1[0.10], f1_25=f1[0.25], f1_50=f1[0.50],
                        edit=edit, pc=pc, oa=oa)


def evaluate(analysis: Analysis, truth_graphs: list[SceneGraph], truth_subtasks: list[dict],
             truth_plan: list[tuple[str, str, str]] | None = None) -> EngineScores:
    """`truth_subtasks`: dicts with start_frame, end_frame (exclusive), hand, object, target; `truth_plan`: step
    keys (node, side, object), e.g. `plan.step_keys_for(truth subtasks)`. GRA forgives half a window."""
    seg = analysis.segmentation
    return compare(analysis.graphs, [s.to_dict() for s in seg.subtasks], analysis.plan.step_keys(), truth_graphs,
                   truth_subtasks, truth_plan, analysis.tracks.fps, analysis.tracks.num_frames, seg.hands,
                   analysis.features.window // 2)
