"""Frame-exact boundaries, the rigid-coupling check, handovers, and the engine's resolution limits."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gfvla_data.boundaries import motion_onset, motion_stop
from gfvla_data.config import EngineConfig
from gfvla_data.evaluation import boundary_shifts, evaluate, format_shift_table, merge_shifts
from gfvla_data.features import compute_features
from gfvla_data.graphs import build_graphs
from gfvla_data.interactions import COUPLED_MOTION, DOCKED, E_OO, NONE, T_OO, label_interactions, runs_of
from gfvla_data.pipeline import analyze
from gfvla_data.plan import step_keys_for
from gfvla_data.segmentation import Subtask
from gfvla_data.tracks import Entity, make_tracks
from gfvla_reproduce.ablation import PAPER_RULES
from gfvla_reproduce.synthetic import SCENARIOS, make_demo, min_jerk

ENTITIES = [
    Entity("left_hand", "hand", "hand"),
    Entity("right_hand", "hand", "hand"),
    Entity("red_cube", "object", "cube"),
    Entity("blue_cube", "object", "cube"),
]


def _carried(block_path: np.ndarray, fps: float = 30.0, noise: float = 0.0, seed: int = 0):
    """The right hand carries red_cube along `block_path` (T, 3) from above; the left hand and blue_cube rest
    far away."""
    t_count = len(block_path)
    pos = np.zeros((t_count, 4, 3))
    pos[:, 0] = (-0.35, -0.25, 0.15)
    pos[:, 3] = (-0.30, 0.30, 0.025)
    pos[:, 2] = block_path
    pos[:, 1] = block_path + (0.0, 0.0, 0.035)
    if noise:
        pos = pos + np.random.default_rng(seed).normal(0.0, noise, pos.shape)
    return make_tracks(ENTITIES, pos, fps)


def _line(x: np.ndarray) -> np.ndarray:
    return np.stack([x, np.full_like(x, 0.0537), np.full_like(x, 0.025)], axis=1)


def _right_runs(tracks, config=None) -> list[tuple[int, int, int]]:
    return runs_of(analyze(tracks, config).labels.ho_relation[:, 1])


# ------------------------------------------------------------------------------------------------------------
# Boundary refinement


def test_motion_onset_and_stop_of_a_smooth_motion_within_a_frame_or_two():
    rng = np.random.default_rng(3)
    errors = []
    for _ in range(20):
        n = int(rng.integers(15, 60))  # 0.5 to 2 s at 30 fps
        length = rng.uniform(0.05, 0.3)
        t0 = 40
        s = min_jerk((np.arange(t0 + n + 40) - t0) / n)
        pos = np.outer(s, [0.6, 0.8, 0.0]) * length + rng.normal(0.0, 0.002, (len(s), 3))
        detected_on, detected_off = t0 + int(rng.integers(-7, 8)), t0 + n + int(rng.integers(-7, 8))
        errors.append(motion_onset(pos, detected_on, 15) - t0)
        errors.append(motion_stop(pos, detected_off, 15) - (t0 + n))
    errors = np.abs(errors)
    assert np.median(errors) <= 1.0 and errors.max() <= 4.0, errors


def test_motion_onset_is_none_where_nothing_moves():
    pos = np.random.default_rng(0).normal(0.0, 0.002, (120, 3)) + 0.1
    assert motion_onset(pos, 60, 15) is None


def test_refinement_puts_boundaries_on_the_frame_and_frame_exact_gra_meets_the_target():
    """The make-example setting (2 mm noise, 1 % dropped entity-frames), every scenario: frame-exact GRA >=
    0.97, the lenient GRA and TSA stay at 1; without refinement frame-exact GRA is clearly lower."""
    scores = {True: [], False: []}
    for scenario in SCENARIOS:
        for seed in range(2):
            demo = make_demo(scenario, seed=seed, noise_m=0.002, drop_rate=0.01)
            truth = build_graphs(demo.truth_tracks, demo.truth_labels)
            for refine in (True, False):
                a = analyze(demo.tracks, EngineConfig(refine_boundaries=refine))
                scores[refine].append(evaluate(a, truth, demo.truth_subtasks, demo.truth_plan))
    refined, plain = scores[True], scores[False]
    assert np.mean([s.gra_exact for s in refined]) >= 0.97
    assert np.mean([s.gra for s in refined]) >= np.mean([s.gra for s in plain]) - 1e-9
    assert np.mean([s.gra for s in refined]) >= 0.99
    assert all(s.tsa == 1.0 for s in refined)
    assert np.mean([s.gra_exact for s in plain]) < np.mean([s.gra_exact for s in refined]) - 0.03


def test_causal_labels_are_never_refined():
    demo = make_demo("pick_place", seed=0, noise_m=0.002)
    causal = EngineConfig(window_mode="causal")
    a = analyze(demo.tracks, causal)
    plain = label_interactions(compute_features(demo.tracks, causal), causal)
    assert (a.labels.ho_relation == plain.ho_relation).all() and (
        a.labels.oo_relation == plain.oo_relation
    ).all()


def test_boundary_shift_table_counts_late_and_early_transitions():
    demo = make_demo("pick_place", seed=0)
    truth = build_graphs(demo.truth_tracks, demo.truth_labels)
    plain = analyze(demo.tracks, EngineConfig(refine_boundaries=False, rigid_coupling=False))
    shifts = boundary_shifts(plain.graphs, truth, max_shift_frames=30)
    # the windowed detector starts Coupled-Motion early and ends it late (the 6 and 7 frames)
    assert shifts["ho:none->coupled_motion"].median < -3
    assert shifts["ho:coupled_motion->docked"].median > 3
    refined = boundary_shifts(analyze(demo.tracks).graphs, truth, max_shift_frames=30)
    assert all(abs(t.median) <= 1 and t.missed == 0 for t in refined.values())
    pooled = merge_shifts([shifts, refined])
    assert len(pooled["ho:none->coupled_motion"].shifts) == 2
    table = format_shift_table(pooled)
    assert "ho:coupled_motion->docked" in table and "p90" in table


# ------------------------------------------------------------------------------------------------------------
# Rigid coupling and handovers


@pytest.mark.parametrize("scenario", ["handover_place", "handover_direct"])
def test_handover_is_two_sequential_subtasks_and_an_executable_plan(scenario):
    for seed in range(2):
        demo = make_demo(scenario, seed=seed, noise_m=0.002, drop_rate=0.01)
        a = analyze(demo.tracks, instruction=demo.instruction)
        subs = [(s.hand, s.object, s.target) for s in a.segmentation.subtasks]
        assert subs == [("right_hand", "red_cube", None), ("left_hand", "red_cube", "green_cuboid")]
        first, second = a.segmentation.subtasks
        assert first.end_frame <= second.start_frame  # the giver has let go when the receiver moves it
        steps = a.plan.to_dict()["steps"]
        assert [st["node"] for st in steps] == ["PickObjDual", "PlaceObjDual"] * 2
        for st in steps:  # a dual step never holds the same object twice
            filled = [v for v in st["param"].values() if v is not None]
            assert len(filled) == 1
        assert "handed over" in steps[1]["reason"] and "takes red_cube over" in steps[2]["reason"]
        assert a.plan.step_keys() == demo.truth_plan


@pytest.mark.parametrize("scenario", ["handover_place", "handover_direct"])
def test_rigid_coupling_check_removes_false_coupled_motion_in_handovers(scenario):
    """A hand moving near a block that another hand moves (reaching in just after it stops, retreating while
    the other carries it) shares high plug-in MI with it; only the rigid check tells them apart."""
    tsa = {True: [], False: []}
    for seed in range(3):
        demo = make_demo(scenario, seed=seed, noise_m=0.002, drop_rate=0.01)
        truth = build_graphs(demo.truth_tracks, demo.truth_labels)
        for rigid in (True, False):
            a = analyze(demo.tracks, EngineConfig(rigid_coupling=rigid))
            tsa[rigid].append(evaluate(a, truth, demo.truth_subtasks, demo.truth_plan).tsa)
    assert tsa[True] == [1.0, 1.0, 1.0]
    assert np.mean(tsa[False]) < 1.0


def test_docked_ends_when_the_other_hand_moves_the_block():
    demo = make_demo("handover_direct", seed=0)
    a = analyze(demo.tracks, EngineConfig(refine_boundaries=False))
    right, left = a.labels.ho_relation[:, 1], a.labels.ho_relation[:, 0]
    taken = int(np.argmax(left == COUPLED_MOTION))
    assert (right[taken:] != DOCKED).all() and (right[:taken] == DOCKED).any()


def test_planner_never_pairs_two_subtasks_of_one_object():
    subs = [
        Subtask(0, 20, "right_hand", "a", None),
        Subtask(15, 40, "left_hand", "a", "b"),
        Subtask(18, 30, "left_hand", "c", None),
    ]
    assert step_keys_for(subs) == [
        ("PickObjDual", "left", "c"),
        ("PickObjDual", "right", "a"),
        ("PlaceObjDual", "left", "c"),
        ("PlaceObjDual", "right", "a"),
        ("PickObjDual", "left", "a"),
        ("PlaceObjDual", "left", "a"),
    ]


def test_paper_literal_recipe_is_the_defaults_with_every_departure_undone():
    from pathlib import Path

    recipe = EngineConfig.from_file(
        Path(__file__).resolve().parents[2] / "recipes" / "engine_paper_literal.yaml"
    )
    assert recipe == dataclasses.replace(EngineConfig(), **PAPER_RULES)


# ------------------------------------------------------------------------------------------------------------
# Resolution limits (docs/engine.md, "Resolution limits")


@pytest.mark.parametrize(
    "factor,refine,expect",
    [
        (1.25, False, "continuous"),
        (0.75, False, "broken"),  # the windowed detector: v_min = quantum / window
        (0.75, True, "continuous"),  # refinement bridges the gaps where the fits see the block still moving
        (0.2, True, "none"),  # 8 mm in all: less than quantum + dead band, no symbol ever changes
    ],
)
def test_slowest_detectable_motion(factor, refine, expect):
    """A block carried at constant speed factor * v_min for 4 s, v_min = quantum_m / window_s (1 cm/s at the
    defaults): below v_min a window can hold no symbol change, so the windowed detector's Coupled-Motion breaks up."""
    cfg = EngineConfig(refine_boundaries=refine)
    v = factor * cfg.quantum_m / cfg.window_s
    fps = 30.0
    t = np.arange(int(6 * fps)) / fps
    tracks = _carried(_line(0.1037 + v * np.clip(t - 1.0, 0.0, 4.0)), fps)
    labels = analyze(tracks, cfg).labels.ho_relation[:, 1]
    cm = [r for r in runs_of(labels) if r[2] == COUPLED_MOTION]
    coverage = (labels[30:150] == COUPLED_MOTION).mean()  # the frames of the motion
    if expect == "continuous":
        assert len(cm) == 1 and coverage >= 0.9
    elif expect == "broken":
        assert len(cm) > 1 and coverage <= 0.7
    else:
        assert cm == []


def _move_rest_move(rest_s: float, noise: float, fps: float = 30.0):
    n = int(fps)
    stroke = 0.1 * min_jerk(np.arange(n) / (n - 1))
    x = np.concatenate(
        [
            np.full(30, 0.1),
            0.1 + stroke,
            np.full(int(round(rest_s * fps)), 0.2),
            0.2 + stroke,
            np.full(40, 0.3),
        ]
    )
    return _carried(_line(x), fps, noise=noise)


def _rest_resolved(tracks, config) -> bool:
    codes = [r[2] for r in _right_runs(tracks, config)]
    return any(
        codes[i - 1 : i + 2] == [COUPLED_MOTION, DOCKED, COUPLED_MOTION] for i in range(1, len(codes) - 1)
    )


@pytest.mark.parametrize(
    "rest_s,refine,resolved",
    [
        (0.7, False, True),
        (0.5, False, False),  # windowed MI alone: about the window minus the motions' slow ends
        (0.6, True, True),
        (0.3, True, False),  # with refinement: about a third of a window plus the slow ends
    ],
)
def test_shortest_resolvable_rest(rest_s, refine, resolved):
    """Two 10 cm strokes of 1 s with a rest between, 2 mm noise: the rest appears as Docked only if long enough."""
    cfg = EngineConfig(refine_boundaries=refine)
    assert _rest_resolved(_move_rest_move(rest_s, 0.002), cfg) is resolved


def test_placement_that_skirts_the_edge_of_d_oo_starts_its_e_oo_at_the_last_entry():
    """The carried block comes within d_oo of blue_cube, swings out again for a few frames and then comes in
    to be set down next to it. The window-mean distance bridges the gap; refined, the E-OO starts where the
    block enters range for the last time, the earlier stretch in range is a pass (T-OO) and the gap has no OO
    relation."""
    t = np.arange(190)
    s = min_jerk((t - 30) / 100)
    x = 0.10 - 0.31 * s
    y = 0.30 + 0.14 * np.exp(-0.5 * ((s - 0.76) / 0.05) ** 2)  # the swing out
    inside = np.hypot(x + 0.30, y - 0.30) <= 0.2  # blue_cube rests at (-0.30, 0.30)
    entries = np.flatnonzero(inside[1:] & ~inside[:-1]) + 1
    exits = np.flatnonzero(~inside[1:] & inside[:-1]) + 1
    assert len(entries) == 2 and len(exits) == 1  # in, out, in
    tracks = _carried(np.stack([x, y, np.full_like(x, 0.025)], axis=1), noise=0.002)
    oo = analyze(tracks).labels.oo_relation[:, 1]
    e_oo = [(s0, e0) for s0, e0, k in runs_of(oo) if k == E_OO]
    assert len(e_oo) == 1 and abs(e_oo[0][0] - entries[1]) <= 2 and e_oo[0][1] == len(t)
    assert (oo[entries[0] + 1 : exits[0] - 1] == T_OO).all()
    assert (oo[exits[0] + 1 : entries[1] - 1] == NONE).all()
    literal = analyze(tracks, EngineConfig(refine_boundaries=False)).labels.oo_relation[:, 1]
    assert (literal[exits[0] : entries[1]] == E_OO).all()  # what the windows alone give


def test_placement_that_follows_a_pass_near_another_block_starts_where_its_partner_comes_into_range():
    """letter_chain's third stroke starts within d_oo of the first (T-OO) and is placed next to the second:
    its E-OO starts where the second comes within d_oo, not where the windows hand over from the T-OO (13
    frames later)."""
    shifts = []
    for seed in range(2):
        demo = make_demo("letter_chain", seed=seed, noise_m=0.002, drop_rate=0.01)
        found = boundary_shifts(
            list(analyze(demo.tracks).graphs), build_graphs(demo.truth_tracks, demo.truth_labels), 30
        )
        shifts += found["oo:t_oo->e_oo"].shifts
        assert found["oo:t_oo->e_oo"].missed == 0
    assert len(shifts) == 2 and max(abs(v) for v in shifts) <= 2, shifts
