"""The online engine: a stream gives what the batch causal run gives, frame for frame; nothing after a frame's
lookahead changes it; every kind of transition of the synthetic set is found within a bounded latency."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gfvla_data.config import EngineConfig
from gfvla_data.errors import ConfigError, GfvlaError
from gfvla_data.evaluation import boundary_shifts, merge_shifts
from gfvla_data.graphs import build_graphs
from gfvla_data.interactions import COUPLED_MOTION, DOCKED
from gfvla_data.online import OnlineEngine, label_online, online_config
from gfvla_data.pipeline import analyze
from gfvla_data.tracks import make_tracks
from gfvla_reproduce.synthetic import SCENARIOS, make_demo


def online(lookahead: int = 0) -> EngineConfig:
    return online_config(lookahead_frames=lookahead)


def stream(tracks, config):
    engine = OnlineEngine(tracks.entities, tracks.fps, config)
    frames = []
    for t in range(tracks.num_frames):
        f = engine.push(
            tracks.position[t],
            tracks.orientation[t],
            tracks.valid[t],
            frame_index=int(tracks.frame_index[t]),
            timestamp=float(tracks.timestamp[t]),
        )
        if f is not None:
            frames.append(f)
    frames += engine.finish()
    return engine, frames


@pytest.mark.parametrize("lookahead", [0, 4])
@pytest.mark.parametrize("scenario", ["two_hands", "handover_direct", "letter_chain"])
def test_a_stream_equals_the_batch_causal_run_frame_for_frame(scenario, lookahead):
    demo = make_demo(scenario, seed=1, noise_m=0.002, drop_rate=0.02)
    cfg = online(lookahead)
    batch = analyze(demo.tracks, cfg)
    engine, frames = stream(demo.tracks, cfg)
    assert len(frames) == demo.tracks.num_frames
    lab = batch.labels
    got = {
        name: np.array([getattr(f, name) for f in frames])
        for name in ("ho_relation", "ho_object", "oo_relation", "oo_object", "ho_mi")
    }
    assert np.array_equal(got["ho_relation"], lab.ho_relation)
    assert np.array_equal(got["ho_object"], lab.ho_object)
    assert np.array_equal(got["oo_relation"], lab.oo_relation)
    assert np.array_equal(got["oo_object"], lab.oo_object)
    # The edges' MI: the stream's incremental histograms against the batch kernels, to rounding.
    mi = batch.features.ho_mi
    assert np.array_equal(np.isnan(got["ho_mi"]), np.isnan(mi))
    assert np.allclose(got["ho_mi"], mi, rtol=0, atol=1e-12, equal_nan=True) and np.nanmax(mi) > 1.0
    assert (lab.ho_relation == COUPLED_MOTION).any() and (lab.ho_relation == DOCKED).any()
    for t in (0, len(frames) // 3, len(frames) // 2, len(frames) - 1):
        assert engine.graph(frames[t]).to_dict() == batch.graphs[t].to_dict()  # MI to 6 decimals


@pytest.mark.parametrize("lookahead", [0, 5])
def test_nothing_after_a_frames_lookahead_changes_its_relations(lookahead):
    demo = make_demo("tower_of_three", seed=0, noise_m=0.002, drop_rate=0.01)
    cfg = online(lookahead)
    full = label_online(demo.tracks, cfg)
    tr = demo.tracks
    for cut in (70, 150, 260):
        prefix = make_tracks(
            tr.entities, tr.position[:cut], tr.fps, orientation=tr.orientation[:cut], valid=tr.valid[:cut]
        )
        part = label_online(prefix, cfg)
        final = cut - lookahead  # frames before this were final when frame cut-1 was seen
        for name in ("ho_relation", "ho_object", "oo_relation", "oo_object"):
            assert np.array_equal(getattr(part, name)[:final], getattr(full, name)[:final]), (cut, name)


def test_every_transition_of_the_synthetic_set_is_found_within_a_bounded_latency():
    """Noiseless, at lookahead 0: every true HO transition is matched by one of the same kind and objects, a
    smooth start from rest at most 15 frames late (the 4 s careful placement; the others within 7; an OO
    relation that begins with the carry begins with it), every other kind at most 5 frames from the truth (a stop:
    five settled samples)."""
    shifts = []
    for scenario in SCENARIOS:
        demo = make_demo(scenario, seed=0)
        a = analyze(demo.tracks, online(0))
        shifts.append(boundary_shifts(a.graphs, build_graphs(demo.truth_tracks, demo.truth_labels), 30))
    pooled = merge_shifts(shifts)
    for kind in ("ho:none->coupled_motion", "ho:coupled_motion->docked", "ho:docked->none"):
        assert pooled[kind].missed == 0, kind
    onsets = pooled["ho:none->coupled_motion"].shifts + pooled["ho:docked->coupled_motion"].shifts
    assert max(onsets) <= 15 and sorted(onsets)[-2] <= 7 and min(onsets) >= 0
    for kind, ts in pooled.items():
        if kind.startswith("oo:none->"):
            assert max(np.abs(ts.shifts), default=0) <= 15, (kind, ts.shifts)
        elif ts.shifts and not kind.endswith("->coupled_motion"):
            assert max(np.abs(ts.shifts)) <= 5, (kind, ts.shifts)
    assert np.median(pooled["ho:docked->none"].shifts) == 0


def test_a_pass_by_never_becomes_a_placement_online():
    for seed in range(3):
        demo = make_demo("pass_by", seed=seed, noise_m=0.002, drop_rate=0.01)
        a = analyze(demo.tracks, online(0), demo.instruction)
        assert [s.target for s in a.segmentation.subtasks] == [None]


def test_online_needs_the_trailing_window_and_says_so():
    with pytest.raises(ConfigError, match="window_mode: causal"):
        EngineConfig(online=True).validate()
    with pytest.raises(GfvlaError, match="online: true"):
        OnlineEngine(make_demo("pick_place").tracks.entities, 30.0, EngineConfig())
    with pytest.raises(ConfigError, match="lookahead_frames"):
        dataclasses.replace(online(), lookahead_frames=-1).validate()


def test_push_refuses_a_frame_of_the_wrong_shape():
    demo = make_demo("pick_place")
    engine = OnlineEngine(demo.tracks.entities, 30.0, online())
    with pytest.raises(GfvlaError, match=r"expected \(5, 3\)"):
        engine.push(np.zeros((4, 3)))
    with pytest.raises(GfvlaError, match="one row per entity"):
        engine.push(np.zeros((5, 3)), valid=np.ones(4, dtype=bool))
