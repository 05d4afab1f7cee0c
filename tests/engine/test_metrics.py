"""Metrics on small hand-computed cases; the arithmetic is in the comments. MS-TCN's F1/edit rules are
re-derived by hand, segment by segment, rather than by running its code."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from gfvla_data.errors import GfvlaError
from gfvla_data.metrics import (
    LabelSegment,
    SegmentCounts,
    edge_accuracy,
    edit_score,
    f1_from_counts,
    f1_scores,
    f1_scores_over_videos,
    frame_accuracy,
    graph_accuracy,
    grasp_success_rate,
    labels_to_time_segments,
    levenshtein,
    ordering_accuracy,
    place_success_rate,
    plan_coverage,
    plan_transferability,
    pose_error_6d,
    segment_counts,
    segments_from_labels,
    sum_counts,
    task_success_rate,
    temporal_segmentation_accuracy,
    verification_correctness,
)
from gfvla_data.scene_graph import Edge, Node, SceneGraph

BG = ("bg",)


def L(s: str) -> list[str]:
    """'AA_B' -> ['A', 'A', 'bg', 'B']: one character per frame, '_' is background."""
    return ["bg" if c == "_" else c for c in s]


# ------------------------------------------------------------------------------------------------------------
# GRA and edge accuracy


def _graph(i: int, dx: float = 0.0, edges=(("left_hand", "cube", "coupled_motion"),)) -> SceneGraph:
    nodes = [
        Node("left_hand", "hand", "hand", (0.1 + dx, 0.0, 0.0, 0.0, 0.0, 0.0)),
        Node("cube", "object", "cube", (0.3, 0.0, 0.0, 0.0, 0.0, 0.0)),
    ]
    return SceneGraph(i, i / 30, nodes, [Edge(*e) for e in edges])


def test_graph_accuracy_counts_missing_frames_and_ignores_extra():
    truth = [_graph(0), _graph(1), _graph(2)]
    pred = [
        _graph(0, dx=0.01),  # 1 cm off: within 2 cm -> equal
        _graph(1, dx=0.03),  # 3 cm off -> not equal
        _graph(5),
    ]  # frame 2 missing -> wrong; frame 5 not in truth -> ignored
    assert graph_accuracy(pred, truth) == pytest.approx(1 / 3)
    assert graph_accuracy(pred, truth, position_tol_m=0.05) == pytest.approx(2 / 3)


def test_edge_accuracy_is_mean_jaccard():
    e1, e2 = ("left_hand", "cube", "coupled_motion"), ("cube", "left_hand", "docked")
    truth = [_graph(0), _graph(1), _graph(2), _graph(3, edges=())]
    pred = [_graph(0), _graph(1, edges=(e1, e2)), _graph(3, edges=())]
    # frame 0: 1/1; frame 1: |{e1}| / |{e1, e2}| = 1/2; frame 2 missing: 0; frame 3 both empty: 1
    assert edge_accuracy(pred, truth) == pytest.approx((1 + 0.5 + 0 + 1) / 4)


def test_graph_accuracy_errors():
    with pytest.raises(GfvlaError, match="truth graphs: empty"):
        graph_accuracy([_graph(0)], [])
    with pytest.raises(GfvlaError, match="frame_index 0 appears twice"):
        graph_accuracy([_graph(0), _graph(0)], [_graph(0)])


# ------------------------------------------------------------------------------------------------------------
# TSA


def test_tsa_hand_case_with_boundary_and_over_segmentation():
    truth = [(0.0, 1.0, "a"), (1.0, 2.5, "b"), (2.5, 4.0, "c")]
    pred = [
        (0.2, 1.4, "a"),  # |0.2|, |0.4| -> match a
        (1.4, 2.0, "b"),  # |0.4|, |0.5| (on the tolerance) -> match b
        (2.0, 3.0, "c"),  # end off by 1.0 -> no
        (3.0, 4.0, "c"),
    ]  # |0.5|, |0.0| -> match c
    r = temporal_segmentation_accuracy(pred, truth)
    # 3 matched / max(3 truth, 4 pred) = 0.75
    assert (r.matched, r.n_truth, r.n_pred, r.tsa) == (3, 3, 4, 0.75)
    # input order does not matter
    assert temporal_segmentation_accuracy(pred[::-1], truth[::-1]) == r


def test_tsa_one_to_one_labels_and_float_slack():
    # two truth segments fit one prediction: only one match -> 1 / max(2, 1)
    r = temporal_segmentation_accuracy([(0.2, 1.2, "a")], [(0.0, 1.0, "a"), (0.3, 1.3, "a")])
    assert (r.matched, r.tsa) == (1, 0.5)
    # same times, other label: no match
    assert temporal_segmentation_accuracy([(0.0, 1.0, "b")], [(0.0, 1.0, "a")]).tsa == 0.0
    # 1.1 - 0.6 is 0.5000000000000001 in floats; it still counts as within 0.5 s
    assert temporal_segmentation_accuracy([(1.1, 2.0, "a")], [(0.6, 2.0, "a")]).matched == 1
    # splitting one truth segment in two: no match, 0 / 2
    assert temporal_segmentation_accuracy([(0, 1, "a"), (1, 2, "a")], [(0, 2, "a")]).tsa == 0.0
    assert temporal_segmentation_accuracy([], []).tsa == 1.0
    assert temporal_segmentation_accuracy([(0, 1, "a")], [(0, 1, "a")], tol_s=0.0).tsa == 1.0


def test_tsa_rejects_bad_segments():
    with pytest.raises(GfvlaError, match=r"truth segments\[0\]: needs finite start_s <= end_s"):
        temporal_segmentation_accuracy([], [(2.0, 1.0, "a")])
    with pytest.raises(GfvlaError, match="expected"):
        temporal_segmentation_accuracy([(0.0, 1.0)], [])


# ------------------------------------------------------------------------------------------------------------
# Frame labels: segments, accuracy


def test_segments_end_exclusive_and_background_dropped():
    # frames: 0 1 2 3 4 5 6 -> A A _ A B B B
    segs = segments_from_labels(L("AA_ABBB"), BG)
    assert segs == [LabelSegment("A", 0, 2), LabelSegment("A", 3, 4), LabelSegment("B", 4, 7)]
    # the last segment ends at len(labels) (MS-TCN), not len - 1 (ASRF)
    assert segments_from_labels(["x"], BG) == [LabelSegment("x", 0, 1)]
    assert segments_from_labels([], BG) == []
    # background=() keeps every run; several background labels; numpy ints
    assert [s.label for s in segments_from_labels(L("A_"), ())] == ["A", "bg"]
    assert segments_from_labels(np.array([0, 1, 1, 2, 0]), background=(0, 2)) == [LabelSegment(1, 1, 3)]


def test_labels_to_time_segments():
    # at 10 fps, frames 1..2 are 0.1 s .. 0.3 s (end exclusive), frame 3 is 0.3 .. 0.4
    assert labels_to_time_segments(L("_AAB"), fps=10, background=BG) == [(0.1, 0.3, "A"), (0.3, 0.4, "B")]


def test_frame_accuracy():
    # a a b b c vs a a b c c: 4 of 5 frames agree
    assert frame_accuracy(list("aabbc"), list("aabcc")) == 0.8
    # ignoring truth 'c' frames leaves frames 0..2, all correct
    assert frame_accuracy(list("aabbc"), list("aabcc"), ignore=("c",)) == 1.0
    with pytest.raises(GfvlaError, match="prediction has 2 frames, truth 3"):
        frame_accuracy("ab", "abc")
    with pytest.raises(GfvlaError, match="no frames to score"):
        frame_accuracy([], [])


# ------------------------------------------------------------------------------------------------------------
# F1@k (MS-TCN rules, re-derived by hand)

TRUTH = L("AAAA_BBBBB")  # A [0,4), B [5,10)
PRED = L("AAA_BBAABB")  # A [0,3), B [4,6), A [6,8), B [8,10)
# IoU = (min(ends) - max(starts)) / (max(ends) - min(starts)), times 0 where labels differ:
#   P1 A[0,3) vs A[0,4): 3/4 = 0.75                               -> best A, 0.75
#   P2 B[4,6) vs B[5,10): (6-5)/(10-4) = 1/6 = 0.167              -> best B, 0.167
#   P3 A[6,8) vs A[0,4): (4-6)/(8-0) = -0.25; vs B: label -> 0    -> best B (index 1), 0.0
#   P4 B[8,10) vs B[5,10): 2/5 = 0.4                              -> best B, 0.4


def test_f1_hand_case_each_threshold():
    # @0.10: P1 TP (hit A), P2 TP (hit B), P3 FP (0 < 0.1), P4 FP (B already hit) -> 2, 2, 0
    assert segment_counts(PRED, TRUTH, 0.10, BG) == SegmentCounts(tp=2, fp=2, fn=0)
    # @0.25: P1 TP, P2 FP (0.167 < 0.25), P3 FP, P4 TP (0.4, B not yet hit) -> 2, 2, 0
    assert segment_counts(PRED, TRUTH, 0.25, BG) == SegmentCounts(tp=2, fp=2, fn=0)
    # @0.50: P1 TP, P2 FP, P3 FP, P4 FP (0.4 < 0.5); B never hit -> 1, 3, 1
    assert segment_counts(PRED, TRUTH, 0.50, BG) == SegmentCounts(tp=1, fp=3, fn=1)
    # F1 = 2PR/(P+R): @0.10 P = 2/4, R = 2/2 -> 2 * 0.5 / 1.5 = 2/3; @0.50 P = 1/4, R = 1/2 -> 2 * 0.125 / 0.75 = 1/3
    f1 = f1_scores(PRED, TRUTH, background=BG)
    assert f1 == pytest.approx({0.10: 2 / 3, 0.25: 2 / 3, 0.50: 1 / 3})


def test_f1_best_iou_already_hit_is_false_positive_with_first_index_on_ties():
    truth = L("AAAAAA_AAAAAA")  # T1 A[0,6), T2 A[7,13)
    pred = L("AAAA_AAA_____")  # P1 A[0,4), P2 A[5,8)
    # P1 vs T1: 4/6 -> TP, hits T1.
    # P2 vs T1: (6-5)/(8-0) = 1/8; vs T2: (8-7)/(13-5) = 1/8. Tie -> first (T1), already hit -> FP,
    # although T2 would qualify at 0.10 (MS-TCN's greedy rule, not an optimal assignment).
    assert segment_counts(pred, truth, 0.10, BG) == SegmentCounts(tp=1, fp=1, fn=1)
    # F1 = 2*1 / (2*1 + 1 + 1) = 0.5
    assert f1_scores(pred, truth, overlaps=(0.10,), background=BG)[0.10] == 0.5


def test_f1_summed_over_videos_not_averaged():
    # video 1 at 0.50: (1, 3, 1) from above; video 2 identical: A and B both TP -> (2, 0, 0)
    videos = [(PRED, TRUTH), (TRUTH, TRUTH)]
    assert sum_counts(segment_counts(p, t, 0.5, BG) for p, t in videos) == SegmentCounts(3, 3, 1)
    # summed: 2*3 / (6 + 3 + 1) = 0.6; the mean of per-video F1s would be (1/3 + 1) / 2 = 0.667
    assert f1_scores_over_videos(videos, overlaps=(0.5,), background=BG)[0.5] == pytest.approx(0.6)


def test_f1_degenerate_cases():
    # nothing to find, nothing predicted: perfect
    assert f1_scores(L("___"), L("___"), background=BG) == {0.10: 1.0, 0.25: 1.0, 0.50: 1.0}
    # truth empty, one predicted segment: all FP (MS-TCN would crash) -> 0
    assert segment_counts(L("_A_"), L("___"), 0.1, BG) == SegmentCounts(0, 1, 0)
    # truth has a segment, nothing predicted: all FN -> 0
    assert segment_counts(L("___"), L("_A_"), 0.1, BG) == SegmentCounts(0, 0, 1)
    assert f1_from_counts(SegmentCounts(0, 0, 1)) == 0.0
    with pytest.raises(GfvlaError, match="overlap"):
        segment_counts(L("A"), L("A"), 0.0, BG)
    with pytest.raises(GfvlaError, match="prediction has 1 frames, truth 2"):
        segment_counts(L("A"), L("AA"), 0.5, BG)
    with pytest.raises(GfvlaError, match="videos: empty"):
        f1_scores_over_videos([])


# ------------------------------------------------------------------------------------------------------------
# Edit score


def test_levenshtein_classic():
    assert levenshtein("kitten", "sitting") == 3  # k->s, e->i, +g
    assert levenshtein("", "abc") == 3
    assert levenshtein("abc", "abc") == 0


def test_edit_score_hand_cases():
    # PRED segments A B A B vs TRUTH A B: 2 deletions -> (1 - 2/4) * 100 = 50
    assert edit_score(PRED, TRUTH, BG) == 50.0
    # A C vs A B D: substitute C->B, insert D -> 2; (1 - 2/3) * 100 = 33.33
    assert edit_score(L("AACC__"), L("ABBB_D"), BG) == pytest.approx(100 / 3)
    # background splits: A _ A is two A segments vs one A: 1 deletion -> (1 - 1/2) * 100 = 50
    assert edit_score(L("A_A"), L("AAA"), BG) == 50.0
    # without dropping background, both have 3 and 1 segments... A bg A vs A: (1 - 2/3) * 100
    assert edit_score(L("A_A"), L("AAA"), ()) == pytest.approx(100 / 3)
    assert edit_score(L("__"), L("__"), BG) == 100.0
    assert edit_score(L("A_"), L("__"), BG) == 0.0  # 1 insertion / max(1, 0)


# ------------------------------------------------------------------------------------------------------------
# Properties of the segmentation metrics

labels_pair = st.integers(1, 25).flatmap(
    lambda n: st.tuples(*(st.lists(st.sampled_from(["bg", "a", "b", "c"]), min_size=n, max_size=n),) * 2)
)


@cache
def _lev_oracle(a: tuple, b: tuple) -> int:
    # independent recursive definition
    if not a or not b:
        return len(a) + len(b)
    return min(
        _lev_oracle(a[1:], b) + 1, _lev_oracle(a, b[1:]) + 1, _lev_oracle(a[1:], b[1:]) + (a[0] != b[0])
    )


@settings(max_examples=150, deadline=None)
@given(labels_pair)
def test_segmentation_scores_are_bounded_and_consistent(pair):
    pred, truth = pair
    n_p, n_t = len(segments_from_labels(pred, BG)), len(segments_from_labels(truth, BG))
    for k, f1 in f1_scores(pred, truth, background=BG).items():
        assert 0.0 <= f1 <= 1.0
        c = segment_counts(pred, truth, k, BG)
        assert c.tp + c.fp == n_p and c.tp + c.fn == n_t
    e = edit_score(pred, truth, BG)
    assert 0.0 <= e <= 100.0
    assert e == edit_score(truth, pred, BG)
    p_seq = tuple(s.label for s in segments_from_labels(pred, BG))
    t_seq = tuple(s.label for s in segments_from_labels(truth, BG))
    assert levenshtein(p_seq, t_seq) == _lev_oracle(p_seq, t_seq)


@settings(max_examples=100, deadline=None)
@given(labels_pair)
def test_identical_inputs_score_perfectly(pair):
    labels = pair[1]
    assert f1_scores(labels, labels, background=BG) == {0.10: 1.0, 0.25: 1.0, 0.50: 1.0}
    assert edit_score(labels, labels, BG) == 100.0
    assert frame_accuracy(labels, labels) == 1.0
    segs = labels_to_time_segments(labels, fps=30, background=BG)
    assert temporal_segmentation_accuracy(segs, segs).tsa == 1.0


# ------------------------------------------------------------------------------------------------------------
# Plans: PC, OA, VC

PICK_L = ("PickObjDual", "left", "red_cube")
PICK_R = ("PickObjDual", "right", "blue_cube")
PLACE_L = ("PlaceObj", "left", "red_cube")
PLACE_R = ("PlaceObj", "right", "blue_cube")


def test_plan_coverage_multiset():
    # truth A B B C, pred B A D: A 1, B min(2, 1) = 1, C 0 -> 2 / 4
    assert plan_coverage(["B", "A", "D"], ["A", "B", "B", "C"]) == 0.5
    assert plan_coverage([PICK_L, PLACE_L], [PICK_L, PLACE_L]) == 1.0
    assert plan_coverage([], [PICK_L]) == 0.0
    with pytest.raises(GfvlaError, match="truth_steps: empty"):
        plan_coverage([PICK_L], [])


def test_ordering_accuracy_hand_cases():
    # truth A B C D, pred B A C D: 6 pairs, 1 discordant (A, B) -> tau = (5 - 1) / 6 = 2/3 -> (2/3 + 1) / 2 = 5/6
    assert ordering_accuracy(
        [PICK_R, PICK_L, PLACE_L, PLACE_R], [PICK_L, PICK_R, PLACE_L, PLACE_R]
    ) == pytest.approx(5 / 6)
    assert ordering_accuracy(list("DCBA"), list("ABCD")) == pytest.approx(0.0)  # tau = -1
    # repeats match k-th to k-th: truth A B A -> (A,0)@0 (B,0)@1 (A,1)@2; pred A A B -> (A,0)@0 (A,1)@1
    # (B,0)@2 pairs (truth, pred) = (0,0) (1,2) (2,1): 2 concordant, 1 discordant -> tau = 1/3 -> OA = 2/3
    assert ordering_accuracy(list("AAB"), list("ABA")) == pytest.approx(2 / 3)
    # unmatched steps are left out: matched A C D in order -> 1
    assert ordering_accuracy(list("AXCD"), list("ABCD")) == pytest.approx(1.0)
    # fewer than 2 matched steps: 1.0 by definition
    assert ordering_accuracy(["A", "C"], ["A", "B"]) == 1.0
    assert ordering_accuracy([], []) == 1.0


@settings(max_examples=100, deadline=None)
@given(st.lists(st.sampled_from("ABCDE"), max_size=10), st.lists(st.sampled_from("ABCDE"), max_size=10))
def test_ordering_accuracy_symmetric_and_bounded(a, b):
    oa = ordering_accuracy(a, b)
    assert 0.0 <= oa <= 1.0
    assert oa == pytest.approx(ordering_accuracy(b, a))
    assert ordering_accuracy(a, a) == pytest.approx(1.0)  # scipy's tau can be 1 - 1e-16
    if b:
        assert plan_coverage(b, b) == 1.0


def test_verification_correctness():
    # T T F F vs T F F T: steps 0 and 2 agree -> 2 / 4
    assert verification_correctness([True, True, False, False], [True, False, False, True]) == 0.5
    assert verification_correctness(np.array([True]), [True]) == 1.0
    with pytest.raises(GfvlaError, match="2 predicted vs 1 observed"):
        verification_correctness([True, False], [True])
    with pytest.raises(GfvlaError, match=r"observed\[0\]: expected a bool"):
        verification_correctness([True], [None])
    with pytest.raises(GfvlaError, match="empty"):
        verification_correctness([], [])


# ------------------------------------------------------------------------------------------------------------
# GSR, PSR, TSR, PTR


@dataclass
class _Event:
    kind: str
    success: bool


def test_grasp_and_place_success_rates():
    events = [
        {"kind": "grasp", "success": True},
        _Event("grasp", False),
        {"kind": "grasp", "success": True},
        _Event("place", True),
        {"kind": "place", "success": False},
    ]
    assert grasp_success_rate(events) == pytest.approx(2 / 3)  # 2 of 3 grasps
    assert place_success_rate(events) == 0.5  # 1 of 2 places
    assert place_success_rate(events[:3]) is None  # no place attempt
    assert grasp_success_rate([]) is None
    with pytest.raises(GfvlaError, match=r"events\[0\]: kind 'push'"):
        grasp_success_rate([{"kind": "push", "success": True}])
    with pytest.raises(GfvlaError, match="has no 'success'"):
        grasp_success_rate([{"kind": "grasp"}])


def test_task_success_and_transferability():
    assert task_success_rate([True, False, True, True]) == 0.75
    assert task_success_rate([]) is None
    # 3 of 5 plans succeed in the target setting: 0.6; source TSR 0.8 -> ratio 0.6 / 0.8 = 0.75
    t = plan_transferability([True, True, False, False, True], source_tsr=0.8)
    assert (t.n_plans, t.n_success) == (5, 3)
    assert t.ptr == pytest.approx(0.6) and t.ratio_to_source == pytest.approx(0.75)
    assert plan_transferability([True], source_tsr=0.0).ratio_to_source is None
    assert plan_transferability([True]).ratio_to_source is None
    assert plan_transferability([]).ptr is None
    with pytest.raises(GfvlaError, match="source_tsr"):
        plan_transferability([True], source_tsr=80)


# ------------------------------------------------------------------------------------------------------------
# 6DPE


def test_pose_error_hand_case():
    # position (0.03, 0.04, 0) -> 0.05 m; yaw 0.2 rad; total 0.05 + 0.1 * 0.2 = 0.07
    e = pose_error_6d((0.03, 0.04, 0.0, 0.0, 0.0, 0.2), (0, 0, 0, 0, 0, 0))
    assert (e.position_m, e.rotation_rad, e.total) == pytest.approx((0.05, 0.2, 0.07))
    # yaw 3.1 vs -3.1 wraps: 2*pi - 6.2 = 0.0832 rad
    assert pose_error_6d((0, 0, 0, 0, 0, 3.1), (0, 0, 0, 0, 0, -3.1)).rotation_rad == pytest.approx(
        2 * math.pi - 6.2
    )
    # lam weighs the angle: 0 + 0.5 * 0.2
    assert pose_error_6d((0, 0, 0, 0.2, 0, 0), (0, 0, 0, 0, 0, 0), lam=0.5).total == pytest.approx(0.1)


def test_pose_error_symmetry():
    pred, true = (0, 0, 0, 0, 0, math.pi / 2 + 0.1), (0, 0, 0, 0, 0, 0)
    assert pose_error_6d(pred, true).rotation_rad == pytest.approx(math.pi / 2 + 0.1)
    assert pose_error_6d(pred, true, symmetry="cube").rotation_rad == pytest.approx(
        0.1
    )  # 90-degree turn is free
    assert pose_error_6d(pred, true, symmetry="box").rotation_rad == pytest.approx(
        math.pi / 2 - 0.1
    )  # |. - pi|
    # The symmetry is about the object's own z axis: a tilted block (roll 60 degrees) turned 90 degrees about
    # its body z is the same pose; turned 90 degrees about the world z it is not (about 1.45 rad even at the best k).
    r_true = Rotation.from_euler("xyz", [math.pi / 3, 0, 0])
    body = (r_true * Rotation.from_euler("z", math.pi / 2)).as_euler("xyz")
    world = (Rotation.from_euler("z", math.pi / 2) * r_true).as_euler("xyz")
    true = (0, 0, 0, math.pi / 3, 0, 0)
    assert pose_error_6d((0, 0, 0, *body), true).rotation_rad == pytest.approx(math.pi / 2)
    assert pose_error_6d((0, 0, 0, *body), true, symmetry="cube").rotation_rad == pytest.approx(0.0, abs=1e-9)
    assert pose_error_6d((0, 0, 0, *world), true, symmetry="cube").rotation_rad > 1.0


def test_pose_error_batch_and_errors():
    pred = np.array([[0.03, 0.04, 0, 0, 0, 0.2], [0, 0, 0, 0, 0, 0]])
    e = pose_error_6d(pred, np.zeros((2, 6)))
    np.testing.assert_allclose(e.total, [0.07, 0.0], atol=1e-12)
    assert e.position_m.shape == (2,)
    with pytest.raises(GfvlaError, match="shape"):
        pose_error_6d(pred, np.zeros((3, 6)))
    with pytest.raises(GfvlaError, match="expected"):
        pose_error_6d((0, 0, 0), (0, 0, 0))
    with pytest.raises(GfvlaError, match="NaN"):
        pose_error_6d((np.nan, 0, 0, 0, 0, 0), (0, 0, 0, 0, 0, 0))
    with pytest.raises(GfvlaError, match="symmetry"):
        pose_error_6d(pred, pred, symmetry="sphere")


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6),
    st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6),
)
def test_pose_error_properties(a, b):
    none = pose_error_6d(a, b)
    cube = pose_error_6d(a, b, symmetry="cube")
    assert 0.0 <= cube.rotation_rad <= none.rotation_rad + 1e-12 <= math.pi + 1e-9
    assert pose_error_6d(a, a, symmetry="cube").total == pytest.approx(0.0, abs=1e-7)
    assert none.rotation_rad == pytest.approx(pose_error_6d(b, a).rotation_rad, abs=1e-9)
