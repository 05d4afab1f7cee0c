"""Score an `Analysis` against ground truth with the paper's metrics (GRA, TSA, PC, OA) and MS-TCN's F1/edit."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from gfvla_data import metrics
from gfvla_data.pipeline import Analysis
from gfvla_data.scene_graph import SceneGraph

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
            out[s["hand"]][f] = f"{s['hand']}:{s['object']}->{s['target']}"
    return out


def evaluate(analysis: Analysis, truth_graphs: list[SceneGraph], truth_subtasks: list[dict],
             truth_plan: list[tuple[str, str, str]] | None = None) -> EngineScores:
    """`truth_subtasks`: dicts with start_frame, end_frame (exclusive), hand, object, target; `truth_plan`: step
    keys (node, side, object), e.g. `plan.step_keys_for(truth subtasks)`."""
    fps = analysis.tracks.fps
    half_window = analysis.features.window // 2
    gra = metrics.graph_accuracy(analysis.graphs, truth_graphs, time_tol_frames=half_window)
    gra_exact = metrics.graph_accuracy(analysis.graphs, truth_graphs)
    seg = analysis.segmentation
    truth_segments = [(s["start_frame"] / fps, s["end_frame"] / fps, f"{s['hand']}:{s['object']}->{s['target']}")
                      for s in truth_subtasks]
    tsa = metrics.temporal_segmentation_accuracy(seg.time_segments(), truth_segments).tsa
    pred_sub = [{"start_frame": s.start_frame, "end_frame": s.end_frame, "hand": s.hand, "object": s.object,
                 "target": s.target} for s in seg.subtasks]
    t_count = analysis.tracks.num_frames
    pred_lab = subtask_frame_labels(pred_sub, seg.hands, t_count)
    true_lab = subtask_frame_labels(truth_subtasks, seg.hands, t_count)
    videos = [(pred_lab[h], true_lab[h]) for h in seg.hands]
    f1 = metrics.f1_scores_over_videos(videos, background=(BACKGROUND,))
    edit = float(np.mean([metrics.edit_score(p, t, background=(BACKGROUND,)) for p, t in videos]))
    pc = oa = None
    if truth_plan:
        truth_keys = list(truth_plan)
        pred_keys = analysis.plan.step_keys()
        pc = metrics.plan_coverage(pred_keys, truth_keys)
        oa = metrics.ordering_accuracy(pred_keys, truth_keys)
    return EngineScores(gra=gra, gra_exact=gra_exact, tsa=tsa, f1_10=f1[0.10], f1_25=f1[0.25], f1_50=f1[0.50],
                        edit=edit, pc=pc, oa=oa)
