"""The interaction state machine on hand-made feature arrays: every rule of the paper, one test each."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gfvla_data.config import EngineConfig
from gfvla_data.features import InfoFeatures, compute_features
from gfvla_data.interactions import COUPLED_MOTION, DOCKED, E_OO, NONE, T_OO, label_interactions, runs
from gfvla_data.tracks import Entity, make_tracks

CFG = EngineConfig(confirm_eoo_by_release=False)


def feats(t_count: int, h_count: int = 1, o_count: int = 2) -> InfoFeatures:
    """Features with nothing going on: everything far apart, MI zero, no trends."""
    oo = np.full((t_count, o_count, o_count), 1.0)
    for i in range(o_count):
        oo[:, i, i] = 0.0
    return InfoFeatures(
        fps=30.0,
        window=30,
        axes=("x", "y", "z"),
        hands=list(range(h_count)),
        objects=list(range(h_count, h_count + o_count)),
        entropy=np.zeros((t_count, h_count + o_count, 3)),
        entropy_total=np.zeros((t_count, h_count + o_count)),
        ho_mi=np.zeros((t_count, h_count, o_count)),
        ho_distance=np.full((t_count, h_count, o_count), 1.0),
        ho_mi_decreasing=np.zeros((t_count, h_count, o_count), bool),
        oo_distance=oo,
        oo_distance_entropy=np.zeros((t_count, o_count, o_count)),
        oo_entropy_decreasing=np.zeros((t_count, o_count, o_count), bool),
    )


def test_coupled_motion_needs_reach_and_mi_above_threshold():
    f = feats(4)
    f.ho_mi[:, 0, 0] = [0.04, 0.06, 0.06, 0.06]
    f.ho_distance[:, 0, 0] = [0.1, 0.1, 0.16, 0.15]
    lab = label_interactions(f, CFG)
    # frame 0: MI below 0.05; frame 2: beyond d_th; frames 1 and 3: both conditions hold (d_th inclusive).
    assert lab.ho_relation[:, 0].tolist() == [NONE, COUPLED_MOTION, NONE, COUPLED_MOTION]
    assert lab.ho_object[:, 0].tolist() == [-1, 0, -1, 0]


def test_nearest_object_wins_and_search_stops_at_first_positive():
    f = feats(1)
    f.ho_mi[0, 0] = [1.0, 1.0]
    f.ho_distance[0, 0] = [0.12, 0.05]
    lab = label_interactions(f, CFG)
    assert lab.ho_object[0, 0] == 1


def test_docked_only_after_coupled_motion_when_mi_falls_low_and_decreasing():
    f = feats(6)
    f.ho_distance[:, 0, 0] = 0.05
    f.ho_mi[:, 0, 0] = [0.0, 1.0, 0.5, 0.01, 0.0, 0.0]
    f.ho_mi_decreasing[:, 0, 0] = [False, False, True, True, False, False]
    lab = label_interactions(f, CFG)
    # frame 0: low MI without prior Coupled-Motion is nothing (a resting hand is never Docked);
    # frame 3: after CM, MI low and decreasing -> Docked; frames 4-5: Docked holds although MI no longer falls.
    assert lab.ho_relation[:, 0].tolist() == [NONE, COUPLED_MOTION, COUPLED_MOTION, DOCKED, DOCKED, DOCKED]


def test_low_mi_after_cm_without_decrease_is_not_docked():
    f = feats(3)
    f.ho_distance[:, 0, 0] = 0.05
    f.ho_mi[:, 0, 0] = [1.0, 0.01, 0.01]
    lab = label_interactions(f, CFG)
    assert lab.ho_relation[:, 0].tolist() == [COUPLED_MOTION, NONE, NONE]


def test_docked_ends_when_hand_leaves_and_cm_resumes_on_regrasp():
    f = feats(5)
    f.ho_distance[:, 0, 0] = [0.05, 0.05, 0.05, 0.2, 0.05]
    f.ho_mi[:, 0, 0] = [1.0, 0.0, 0.0, 0.0, 0.0]
    f.ho_mi_decreasing[:, 0, 0] = True
    lab = label_interactions(f, CFG)
    assert lab.ho_relation[:, 0].tolist() == [COUPLED_MOTION, DOCKED, DOCKED, NONE, NONE]
    f.ho_mi[4, 0, 0] = 2.0
    assert label_interactions(f, CFG).ho_relation[4, 0] == COUPLED_MOTION


def test_oo_only_with_an_ho_relation():
    f = feats(2)
    f.oo_distance[:, 0, 1] = f.oo_distance[:, 1, 0] = 0.05
    f.oo_entropy_decreasing[:, 0, 1] = True
    lab = label_interactions(f, CFG)
    assert (lab.oo_relation == NONE).all()


def test_t_oo_while_entropy_rises_then_e_oo_sticky_until_separation():
    f = feats(6)
    f.ho_distance[:, 0, 0] = 0.05
    f.ho_mi[:, 0, 0] = 1.0
    f.oo_distance[:, 0, 1] = f.oo_distance[:, 1, 0] = [0.3, 0.19, 0.15, 0.1, 0.19, 0.21]
    f.oo_entropy_decreasing[:, 0, 1] = f.oo_entropy_decreasing[:, 1, 0] = [
        False,
        False,
        True,
        False,
        False,
        False,
    ]
    lab = label_interactions(f, CFG)
    assert lab.oo_relation[:, 0].tolist() == [NONE, T_OO, E_OO, E_OO, E_OO, NONE]
    assert lab.oo_object[2, 0] == 1


def test_docked_hand_makes_near_pair_e_oo():
    f = feats(3)
    f.ho_distance[:, 0, 0] = 0.05
    f.ho_mi[:, 0, 0] = [1.0, 0.0, 0.0]
    f.ho_mi_decreasing[:, 0, 0] = True
    f.oo_distance[:, 0, 1] = f.oo_distance[:, 1, 0] = 0.1
    lab = label_interactions(f, CFG)
    assert lab.oo_relation[:, 0].tolist() == [T_OO, E_OO, E_OO]


def _carry_past(f: InfoFeatures, t_count: int, released: bool) -> None:
    """Hand carries object 0 throughout; object 1 is near (E-OO by entropy) in the middle frames."""
    f.ho_distance[:, 0, 0] = 0.05
    f.ho_mi[:, 0, 0] = 1.0
    near = np.zeros(t_count, bool)
    near[3:7] = True
    d = np.where(near, 0.1, 0.5)
    f.oo_distance[:, 0, 1] = f.oo_distance[:, 1, 0] = d
    f.oo_entropy_decreasing[3:7, 0, 1] = f.oo_entropy_decreasing[3:7, 1, 0] = True
    if released:  # the hand lets go at frame 6, next to object 1
        f.ho_distance[6:, 0, 0] = 0.5
        f.oo_distance[6:, 0, 1] = f.oo_distance[6:, 1, 0] = 0.1


def test_pass_by_e_oo_is_demoted_offline_but_kept_online():
    f = feats(10)
    _carry_past(f, 10, released=False)
    offline = label_interactions(f, EngineConfig())
    assert (offline.oo_relation[3:7, 0] == T_OO).all()
    online = label_interactions(f, EngineConfig(window_mode="causal"))
    assert (online.oo_relation[3:7, 0] == E_OO).all()


def test_placement_confirmed_by_release_and_its_approach_promoted():
    f = feats(10)
    _carry_past(f, 10, released=True)
    f.oo_entropy_decreasing[3, 0, 1] = f.oo_entropy_decreasing[3, 1, 0] = (
        False  # approach still at speed: T-OO
    )
    lab = label_interactions(f, EngineConfig())
    assert lab.ho_relation[5, 0] == COUPLED_MOTION and lab.ho_relation[6, 0] == NONE
    assert (lab.oo_relation[3:6, 0] == E_OO).all()
    literal = label_interactions(f, EngineConfig(confirm_eoo_by_release=False))
    assert literal.oo_relation[3, 0] == T_OO


def test_nan_features_claim_no_interaction():
    f = feats(3)
    f.ho_distance[:] = np.nan
    f.ho_mi[:] = np.nan
    assert (label_interactions(f, CFG).ho_relation == NONE).all()


def test_both_hands_labelled_independently():
    f = feats(2, h_count=2)
    f.ho_distance[:, 1, 1] = 0.05
    f.ho_mi[:, 1, 1] = 1.0
    lab = label_interactions(f, CFG)
    assert (lab.ho_relation[:, 0] == NONE).all() and (lab.ho_relation[:, 1] == COUPLED_MOTION).all()
    assert (lab.ho_object[:, 1] == 1).all()


def test_mi_threshold_is_a_real_knob():
    f = feats(1)
    f.ho_distance[0, 0, 0] = 0.05
    f.ho_mi[0, 0, 0] = 0.3
    assert label_interactions(f, CFG).ho_relation[0, 0] == COUPLED_MOTION
    strict = EngineConfig(mi_threshold=0.5, confirm_eoo_by_release=False)
    assert label_interactions(f, strict).ho_relation[0, 0] == NONE


def test_runs():
    assert runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)]
    assert runs(np.array([], bool)) == []


@settings(max_examples=25, deadline=None)
@given(
    t_count=st.integers(1, 60),
    o_count=st.integers(0, 4),
    seed=st.integers(0, 2**31 - 1),
    drop=st.floats(0.0, 0.9),
)
def test_state_machine_never_crashes_on_random_tracks(t_count, o_count, seed, drop):
    rng = np.random.default_rng(seed)
    ents = [Entity("left_hand", "hand", "hand"), Entity("right_hand", "hand", "hand")]
    ents += [Entity(f"o{i}", "object", "cube") for i in range(o_count)]
    pos = rng.uniform(-0.3, 0.3, (t_count, len(ents), 3)).cumsum(axis=0) * 0.05
    valid = rng.random((t_count, len(ents))) > drop
    tracks = make_tracks(ents, pos, 30.0, valid=valid)
    for cfg in (
        EngineConfig(),
        EngineConfig(window_mode="causal", trend_rule="slope", estimator="miller_madow"),
    ):
        lab = label_interactions(compute_features(tracks, cfg), cfg)
        assert lab.ho_relation.shape == (t_count, 2)
        assert set(np.unique(lab.ho_relation)) <= {NONE, COUPLED_MOTION, DOCKED}
        assert set(np.unique(lab.oo_relation)) <= {NONE, E_OO, T_OO}
        # an OO relation only ever accompanies an HO relation
        assert not np.any((lab.oo_relation != NONE) & (lab.ho_relation == NONE))
        assert ((lab.ho_object >= 0) == (lab.ho_relation != NONE)).all()
