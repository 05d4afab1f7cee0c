"""The crowded and simultaneous synthetic scenarios: their scripted truth says what they claim, and the engine's
accuracy on them, offline and online."""

from __future__ import annotations

import numpy as np
import pytest

from gfvla_data.config import EngineConfig
from gfvla_data.interactions import COUPLED_MOTION, E_OO
from gfvla_data.online import online_config
from gfvla_reproduce.online_study import score_settings
from gfvla_reproduce.synthetic import CROWDED_SCENARIOS, SCENARIOS, make_demo


def positions(demo, name):
    return demo.truth_tracks.position[:, demo.truth_tracks.entity_index(name)]


def test_crowded_row_is_blocks_6_cm_apart_and_the_placement_is_essential_from_the_first_frame():
    demo = make_demo("crowded_row", seed=0)
    start = [positions(demo, f"cube_{i}")[0] for i in range(5)]
    gaps = [np.linalg.norm(b - a) for a, b in zip(start, start[1:])]
    assert np.allclose(gaps, 0.06, atol=0.01)
    lab = demo.truth_labels
    right = lab.hands.index(demo.truth_tracks.entity_index("right_hand"))
    carry = lab.ho_relation[:, right] == COUPLED_MOTION
    cube_4 = lab.objects.index(demo.truth_tracks.entity_index("cube_4"))
    # cube_4 is within d_oo of the middle cube all along: E-OO with it from the carry's first frame.
    assert np.all(lab.oo_relation[carry, right] == E_OO) and np.all(lab.oo_object[carry, right] == cube_4)
    assert "crowded_row" not in SCENARIOS  # measured beside the example set, not in it


def test_letter_tight_sets_each_cube_against_the_one_before():
    demo = make_demo("letter_tight", seed=0)
    end = [positions(demo, f"cube_{i}")[-1] for i in range(4)]
    assert all(np.linalg.norm(end[i] - end[i - 1]) == pytest.approx(0.06, abs=1e-9) for i in range(1, 4))
    assert [s["target"] for s in demo.truth_subtasks] == [None, "cube_0", "cube_1", "cube_2"]


def test_two_hands_crowded_moves_two_blocks_of_one_cluster_at_the_same_time():
    demo = make_demo("two_hands_crowded", seed=0)
    cm = demo.truth_labels.ho_relation == COUPLED_MOTION
    assert np.array_equal(cm[:, 0], cm[:, 1]) and cm[:, 0].sum() > 40
    cluster = [positions(demo, n)[0] for n in ("cube_l", "cube_m", "cube_r")]
    assert np.linalg.norm(cluster[1] - cluster[0]) == pytest.approx(0.06, abs=0.01)


def test_accuracy_on_the_crowded_scenarios_offline_and_online():
    """2 mm noise, 1 % dropped frames, 2 seeds: frame-exact GRA offline >= 0.95 on all three: the row 6 cm apart
    (whose second placement's approach is a T-OO with a nearer block passed on the way until the partner's last
    entry into range, more than half a window before the windows see the E-OO), a letter built block against
    block, and both hands at once. Online (lookahead 0) >= 0.9 on the last two; every plan right."""
    demos = [
        make_demo(sc, seed=s, noise_m=0.002, drop_rate=0.01) for sc in CROWDED_SCENARIOS for s in range(2)
    ]
    offline, online = score_settings(demos, [("offline", EngineConfig()), ("online", online_config())])
    for sc in CROWDED_SCENARIOS:
        assert offline.per_scenario[sc]["gra_exact"] >= 0.95, (sc, offline.per_scenario[sc])
    for sc in ("letter_tight", "two_hands_crowded"):
        assert online.per_scenario[sc]["gra_exact"] >= 0.9, (sc, online.per_scenario[sc])
    assert offline.mean["plan_right"] == 1.0 and online.mean["plan_right"] == 1.0
