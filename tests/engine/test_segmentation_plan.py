"""Segmentation, planner, cross-hand rule and the engine's accuracy on synthetic demos with exact ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from gfvla_data.config import EngineConfig
from gfvla_data.crosshand import agreement_rate, choose_hand, score_choice
from gfvla_data.errors import GfvlaError
from gfvla_data.evaluation import evaluate
from gfvla_data.graphs import build_graphs
from gfvla_data.interactions import COUPLED_MOTION, DOCKED, E_OO, NONE, T_OO, FrameLabels
from gfvla_data.pipeline import analyze
from gfvla_data.plan import PLAN_SCHEMA, Plan, step_keys_for
from gfvla_data.segmentation import Subtask, segment
from gfvla_data.tracks import Entity, make_tracks
from gfvla_reproduce.synthetic import SCENARIOS, make_demo


def _tracks(t_count=12, objects=("a", "b", "c")):
    ents = [Entity("left_hand", "hand", "hand"), Entity("right_hand", "hand", "hand")]
    ents += [Entity(o, "object", "cube") for o in objects]
    return make_tracks(ents, np.zeros((t_count, len(ents), 3)), 10.0)


def _labels(t_count, ho, oo=None, hands=(0, 1), objects=(2, 3, 4)):
    """ho / oo: per hand a list of (start, end, code, object slot[, other slot])."""
    h = len(hands)
    lab = FrameLabels(
        hands=list(hands),
        objects=list(objects),
        ho_relation=np.zeros((t_count, h), np.int8),
        ho_object=np.full((t_count, h), -1, np.int16),
        oo_relation=np.zeros((t_count, h), np.int8),
        oo_object=np.full((t_count, h), -1, np.int16),
    )
    for k, spans in ho.items():
        for s, e, code, m in spans:
            lab.ho_relation[s:e, k] = code
            lab.ho_object[s:e, k] = m
    for k, spans in (oo or {}).items():
        for s, e, code, b in spans:
            lab.oo_relation[s:e, k] = code
            lab.oo_object[s:e, k] = b
    return lab


def test_subtask_spans_first_cm_to_release_after_e_oo_and_t_oo_is_dropped():
    lab = _labels(
        12, {1: [(2, 6, COUPLED_MOTION, 0), (6, 9, DOCKED, 0)]}, {1: [(3, 4, T_OO, 2), (5, 9, E_OO, 1)]}
    )
    seg = segment(lab, _tracks(), EngineConfig())
    assert [(p.relation, p.start_frame, p.end_frame) for p in seg.primitives] == [
        ("coupled_motion", 2, 6),
        ("e_oo", 5, 9),
        ("docked", 6, 9),
    ]
    assert len(seg.subtasks) == 1
    s = seg.subtasks[0]
    assert (s.start_frame, s.end_frame, s.hand, s.object, s.target) == (2, 9, "right_hand", "a", "b")
    assert s.label == "right_hand:a->b"
    prim, sub = seg.frame_indices()
    assert sub[:, 1].tolist() == [-1, -1] + [0] * 7 + [-1] * 3
    assert prim[2, 1] == 0 and prim[7, 1] == 2 and (prim[:, 0] == -1).all()


def test_regrasp_without_e_oo_stays_one_subtask():
    # put down (no E-OO), regrasp the same block, then place it next to c
    lab = _labels(
        12,
        {0: [(1, 3, COUPLED_MOTION, 0), (5, 8, COUPLED_MOTION, 0), (8, 10, DOCKED, 0)]},
        {0: [(7, 10, E_OO, 2)]},
    )
    seg = segment(lab, _tracks(), EngineConfig())
    assert [(s.start_frame, s.end_frame, s.target) for s in seg.subtasks] == [(1, 10, "c")]


def test_block_moved_to_free_spot_then_another_block_gives_two_subtasks():
    lab = _labels(12, {0: [(1, 4, COUPLED_MOTION, 0), (6, 9, COUPLED_MOTION, 1)]})
    seg = segment(lab, _tracks(), EngineConfig())
    assert [(s.object, s.target, s.start_frame, s.end_frame) for s in seg.subtasks] == [
        ("a", None, 1, 4),
        ("b", None, 6, 9),
    ]


def test_min_segment_drops_short_primitives():
    lab = _labels(12, {0: [(1, 2, COUPLED_MOTION, 0), (4, 10, COUPLED_MOTION, 1)]})
    seg = segment(lab, _tracks(), EngineConfig(min_segment_s=0.3))  # 3 frames at 10 fps
    assert [s.object for s in seg.subtasks] == ["b"]
    assert all(p.end_frame - p.start_frame >= 3 for p in seg.primitives)


def test_simultaneous_subtasks_form_dual_steps():
    subs = [
        Subtask(0, 10, "right_hand", "a", "b"),
        Subtask(3, 12, "left_hand", "c", None),
        Subtask(20, 30, "right_hand", "b", None),
    ]
    assert step_keys_for(subs) == [
        ("PickObjDual", "left", "c"),
        ("PickObjDual", "right", "a"),
        ("PlaceObjDual", "left", "c"),
        ("PlaceObjDual", "right", "a"),
        ("PickObjDual", "right", "b"),
        ("PlaceObjDual", "right", "b"),
    ]


def test_plan_shape_and_round_trip():
    demo = make_demo("two_hands", seed=0)
    plan = analyze(demo.tracks, instruction=demo.instruction).plan
    d = plan.to_dict()
    assert d["schema"] == PLAN_SCHEMA and d["task"] == demo.instruction
    assert [s["node"] for s in d["steps"]] == ["PickObjDual", "PlaceObjDual"]
    place = d["steps"][1]["param"]
    assert place["left"]["object"] == "blue_cube" and place["left"]["target"] == "green_cuboid"
    assert place["right"]["object"] == "red_cube" and len(place["right"]["pose"]) == 6
    assert all(s["reason"] and s["verify"] for s in d["steps"])
    paper = plan.to_paper_json()
    assert list(paper[-1]) == ["Final Analysis"] and paper[-1]["Final Analysis"] == plan.final_analysis
    again = Plan.from_dict(d)
    assert again.step_keys() == plan.step_keys()
    with pytest.raises(GfvlaError, match="lacks"):
        Plan.from_dict({"schema": PLAN_SCHEMA, "steps": [{"node": "PickObjDual"}]})
    with pytest.raises(GfvlaError, match="param"):
        Plan.from_dict(
            {
                "schema": PLAN_SCHEMA,
                "steps": [{"node": "PickObjDual", "param": {"middle": "a"}, "reason": "", "verify": ""}],
            }
        )


def test_cross_hand_rule_and_reward():
    # A block on the left, nearer the left hand, to be placed on the right (nearer the right hand): the right
    # hand fetches it, reaching across, and places it in its own half.
    chosen, d = choose_hand((-0.3, 0, 0), (0.3, 0, 0), (-0.1, 0.2, 0), (0.25, 0.1, 0))
    assert chosen == "right" and d[0] < d[1] and d[3] < d[2]
    assert choose_hand((-0.3, 0, 0), (0.3, 0, 0), (0.1, 0.2, 0), (-0.25, 0.1, 0))[0] == "left"
    # A target equally near both hands: the hand nearer the block.
    assert choose_hand((-0.3, 0, 0), (0.3, 0, 0), (0.1, 0.2, 0), (0.0, 0.1, 0))[0] == "right"
    assert choose_hand((-0.3, 0, 0), (0.3, 0, 0), (-0.1, 0.2, 0), (0.0, 0.1, 0))[0] == "left"
    agree = score_choice((-0.3, 0, 0), (0.3, 0, 0), (0, 0.2, 0), (0.25, 0.1, 0), used="right", bonus=2.0)
    disagree = score_choice((-0.3, 0, 0), (0.3, 0, 0), (0, 0.2, 0), (0.25, 0.1, 0), used="left", penalty=-0.5)
    assert (agree.reward, disagree.reward) == (2.0, -0.5)
    assert agreement_rate([agree, disagree, agree]) == pytest.approx(2 / 3)
    assert agreement_rate([score_choice((0, 0, 0), (1, 0, 0), (0, 0, 0), (1, 0, 0), used=None)]) is None


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_noiseless_labels_match_truth_up_to_window_blur(scenario):
    demo = make_demo(scenario, seed=0)
    a = analyze(demo.tracks)
    s = evaluate(a, build_graphs(demo.truth_tracks, demo.truth_labels), demo.truth_subtasks, demo.truth_plan)
    assert s.gra == 1.0 and s.tsa == 1.0 and s.pc == 1.0 and s.oa == 1.0
    # the window really blurs transitions (the tolerance is doing work) where boundaries are not refined
    plain = evaluate(
        analyze(demo.tracks, EngineConfig(refine_boundaries=False)),
        build_graphs(demo.truth_tracks, demo.truth_labels),
        demo.truth_subtasks,
        demo.truth_plan,
    )
    assert plain.gra_exact < 1.0 and s.gra_exact >= plain.gra_exact


def test_noisy_tracks_meet_the_accuracy_targets():
    """2 mm noise per axis and 1 % dropped entity-frames over every scenario and several seeds."""
    gra, tsa = [], []
    for scenario in SCENARIOS:
        for seed in range(4):
            demo = make_demo(scenario, seed=seed, noise_m=0.002, drop_rate=0.01)
            s = evaluate(
                analyze(demo.tracks),
                build_graphs(demo.truth_tracks, demo.truth_labels),
                demo.truth_subtasks,
                demo.truth_plan,
            )
            gra.append(s.gra)
            tsa.append(s.tsa)
    assert np.mean(gra) >= 0.97, gra
    assert np.mean(tsa) >= 0.95, tsa


def test_paper_literal_quantization_breaks_under_noise():
    """The dead band and smoothing are what make 2 mm noise harmless: without them the MI of a resting block's
    flicker reads as Coupled-Motion (this test shows the effect of those knobs)."""
    literal = EngineConfig(smoothing_samples=1, deadband_m=0.0)
    demo = make_demo("resting_hand", seed=1, noise_m=0.002, drop_rate=0.01)
    truth = build_graphs(demo.truth_tracks, demo.truth_labels)
    robust = evaluate(analyze(demo.tracks), truth, demo.truth_subtasks, demo.truth_plan)
    naive = evaluate(analyze(demo.tracks, literal), truth, demo.truth_subtasks, demo.truth_plan)
    assert robust.gra >= 0.97 and robust.tsa == 1.0
    assert naive.gra < 0.9 and naive.tsa < 1.0


def test_pass_by_never_becomes_a_placement():
    for seed in range(4):
        demo = make_demo("pass_by", seed=seed, noise_m=0.002, drop_rate=0.01)
        a = analyze(demo.tracks)
        assert [s.target for s in a.segmentation.subtasks] == [None]
        assert all(p.relation != "e_oo" for p in a.segmentation.primitives)
        place = [st for st in a.plan.to_dict()["steps"] if st["node"] == "PlaceObjDual"]
        assert place[0]["param"]["right"]["target"] is None
        # the brush past the blue block is seen, as T-OO, in the frame labels
        assert (a.labels.oo_relation == T_OO).any()
    # and read literally (no confirmation by release), the paper's rule would have called part of it E-OO
    literal = analyze(make_demo("pass_by", seed=0).tracks, EngineConfig(confirm_eoo_by_release=False))
    assert (literal.labels.oo_relation == E_OO).any()


def test_resting_hand_never_docks():
    for seed in range(3):
        demo = make_demo("resting_hand", seed=seed, noise_m=0.002, drop_rate=0.01)
        a = analyze(demo.tracks)
        left = a.labels.hands.index(demo.tracks.entity_index("left_hand"))
        assert (a.labels.ho_relation[:, left] == NONE).all()
        assert [s.hand for s in a.segmentation.subtasks] == ["right_hand"]


def test_letter_stroke_relates_to_the_stroke_placed_before_it():
    """The third stroke comes within d_oo of the first before the second and is set down next to the second.
    The paper's rule takes the nearest block on entering range and keeps it (E-OO is sticky), so it relates
    the stroke to the first; with `eoo_partner="last_placed"` (the default) it relates it to the block let go
    of last."""
    for seed in range(2):
        demo = make_demo("letter_chain", seed=seed, noise_m=0.002, drop_rate=0.01)
        want = [(s["object"], s["target"]) for s in demo.truth_subtasks]
        assert want[-1] == ("blue_cuboid", "red_cuboid")
        got = [(s.object, s.target) for s in analyze(demo.tracks).segmentation.subtasks]
        assert got == want
        nearest = analyze(demo.tracks, EngineConfig(eoo_partner="nearest")).segmentation.subtasks
        assert (nearest[-1].object, nearest[-1].target) == ("blue_cuboid", "red_cube")


def test_a_block_set_down_near_one_that_is_taken_up_later_has_no_placement_partner():
    """The letter's first stroke goes to its spot within d_oo of the third stroke, still waiting at its start.
    Read literally (Docked + nearest block in range = E-OO) the first stroke is placed "to" the waiting block;
    with `eoo_partner_stays` (the default) a partner that a hand takes up later is no placement partner (T-OO)."""
    demo = make_demo("letter_chain", seed=0, noise_m=0.002, drop_rate=0.01)
    assert demo.truth_subtasks[0]["object"] == "red_cube" and demo.truth_subtasks[0]["target"] is None
    first = analyze(demo.tracks).segmentation.subtasks[0]
    assert (first.object, first.target) == ("red_cube", None)
    literal = analyze(demo.tracks, EngineConfig(eoo_partner_stays=False)).segmentation.subtasks[0]
    assert (literal.object, literal.target) == ("red_cube", "blue_cuboid")
