"""Datasets at the control rate (`gfvla convert trials --fps 5`): frames at the command instants, each frame's
action the command issued then, images and state sampled there, and the engine's features from the 30 Hz source grid."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import one_line_error

import fixtures.bagmaker as bm
from gfvla_conversion.common.episode import DUAL_ARM_NAMES
from gfvla_conversion.common.errors import ConversionError
from gfvla_conversion.readers.timebase import stride_for, to_dataset_frames
from gfvla_conversion.readers.trials import read_trial
from gfvla_data.pipeline import analyze

RECIPE = Path(__file__).resolve().parents[2] / "recipes" / "gfvla_sim_trials.yaml"
COL = {n: i for i, n in enumerate(DUAL_ARM_NAMES)}
CMD_T0 = -0.02  # the bag maker's first command (s since T0), 5 Hz


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    return bm.write_trial(tmp_path_factory.mktemp("trial") / "trial.mcap", duration=3.0)


@pytest.fixture(scope="module")
def episode(bag):
    return read_trial(bag, RECIPE, dataset_fps=5)


def test_frames_are_the_command_instants(episode):
    n = episode.num_frames
    assert episode.fps == 5.0 and n >= 14
    assert np.array_equal(episode.timestamps, np.arange(n) / 5.0)
    k = np.arange(n)
    t = CMD_T0 + 0.2 * k  # sensor time of frame k = command k's stamp
    # action = the command issued at that instant (left target = the pose 0.2 s ahead, gripper command = k %
    # 2), for every command stream, although the streams' stamps differ by a few ms
    np.testing.assert_allclose(episode.action[:, COL["left_gripper"]], k % 2, atol=0)
    np.testing.assert_allclose(episode.action[:, COL["left_x"]], 0.1 + 0.2 * (t + 0.2), atol=2e-6)
    np.testing.assert_allclose(episode.action[:, COL["right_x"]], -0.1 - 0.1 * (t + 0.2), atol=2e-6)
    # state sampled at the same instant (frame 0 precedes the first state sample by 57 ms: held)
    np.testing.assert_allclose(episode.state[1:, COL["left_x"]], 0.1 + 0.2 * t[1:], atol=2e-6)
    # the image nearest that instant: top frame j (grey 4 j) at j / 30 s, j = 6 k - 1 is 13 ms away
    grey = [int(np.asarray(img).mean().round()) for img in episode.cameras["top"]]
    assert grey[1:] == [4 * (6 * i - 1) % 256 for i in k[1:]]


def test_the_engine_sees_the_source_rate(episode):
    tr = episode.tracks
    assert tr.fps == 30.0 and tr.num_frames >= 6 * (episode.num_frames - 1) + 1
    assert np.array_equal(episode.analysis_frames, 6 * np.arange(episode.num_frames))
    np.testing.assert_allclose(tr.timestamp[episode.analysis_frames], episode.timestamps, atol=1e-9)
    assert episode.metadata["time_base"]["analysis_fps"] == 30.0
    analysis = analyze(tr, instruction=episode.instruction)
    out_ep, out = to_dataset_frames(episode, analysis)
    assert out.features.window == 30  # a 1 s window of 30 samples, not the 5 a 5 Hz grid would hold
    idx = episode.analysis_frames
    np.testing.assert_array_equal(out.features.ho_mi, analysis.features.ho_mi[idx])
    np.testing.assert_array_equal(out.labels.ho_relation, analysis.labels.ho_relation[idx])
    assert [g.frame_index for g in out.graphs] == list(range(episode.num_frames))
    assert [g.edge_set() for g in out.graphs] == [analysis.graphs[j].edge_set() for j in idx]
    assert out_ep.tracks.num_frames == episode.num_frames and out_ep.analysis_frames is None
    np.testing.assert_array_equal(out_ep.tracks.position, tr.position[idx])
    seg = out.segmentation
    assert seg.fps == 5.0 and seg.num_frames == episode.num_frames
    for a, b in zip(seg.primitives, analysis.segmentation.primitives):
        assert a.start_frame == -(-b.start_frame // 6) and a.end_frame == min(
            -(-b.end_frame // 6), seg.num_frames
        )


def test_same_rate_keeps_the_grid(bag):
    ep = read_trial(bag, RECIPE, dataset_fps=30)
    assert ep.fps == 30.0 and ep.analysis_frames is None and ep.tracks.num_frames == ep.num_frames
    assert to_dataset_frames(ep, "unchanged") == (ep, "unchanged")


def test_a_rate_that_does_not_divide_is_one_line(bag):
    one_line_error(ConversionError, lambda: read_trial(bag, RECIPE, dataset_fps=7), "--fps 7", "30")
    one_line_error(ConversionError, lambda: stride_for(30.0, 60.0, "x"), "--fps 60")
    one_line_error(ConversionError, lambda: stride_for(30.0, 2.5, "x"), "whole number")


def test_demo_at_a_lower_rate_writes_a_dataset(tmp_path):
    """A demonstration converted with --fps: frames every stride-th video frame, action = the next dataset
    frame's hand pose, the engine still on the video rate, and the writer takes the result."""
    import dataclasses
    import json

    import fixtures.datasets as dfx
    from gfvla_conversion.readers.timebase import demo_at_rate
    from gfvla_conversion.write.writer import EnrichedDatasetWriter

    ep = dfx.make_episode()
    low = demo_at_rate(ep, 5)  # 10 fps video -> 5 fps dataset
    assert low.fps == 5.0 and low.num_frames == 20 and len(low.cameras["top"]) == 20
    np.testing.assert_array_equal(low.state, ep.state[::2])
    np.testing.assert_array_equal(low.action[:-1], low.state[1:])  # the pose one dataset frame (0.2 s) later
    assert low.tracks.num_frames == ep.num_frames and low.metadata["time_base"]["analysis_fps"] == 10.0
    out_ep, analysis = to_dataset_frames(low, dfx.analyze(low.tracks))
    assert analysis.features.window == dfx.CONFIG.window_samples(10.0)
    with EnrichedDatasetWriter(
        tmp_path / "ds", dataclasses.replace(dfx.spec(), fps=5), engine_config=dfx.CONFIG
    ) as w:
        w.add_episode(out_ep, analysis)
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert info["fps"] == 5 and info["total_frames"] == 20
    one_line_error(ConversionError, lambda: demo_at_rate(ep, 3), "--fps 3", "10")


# --- the run's one time base
# ------------------------------------------------------------------------------------------------------------


def test_a_run_has_one_typed_time_base_worked_out_from_fps_the_map_and_its_grid():
    import dataclasses

    from gfvla_conversion.readers.timebase import RunTimeBase, demos_time_base, trials_time_base
    from gfvla_conversion.readers.topic_map import load_topic_map

    tm = load_topic_map(RECIPE)
    assert tm.dataset_fps is None and tm.fps == 30
    assert trials_time_base(tm, None, "x") == RunTimeBase(30, 30.0)  # the map's fps
    assert trials_time_base(tm, 5, "x") == RunTimeBase(5, 30.0) and RunTimeBase(5, 30.0).stride == 6  # --fps
    at_5 = dataclasses.replace(tm, dataset_fps=5.0)
    assert trials_time_base(at_5, None, "x") == RunTimeBase(5, 30.0)  # the map's dataset_fps
    assert trials_time_base(at_5, 10, "x") == RunTimeBase(10, 30.0)  # --fps over the map's
    assert demos_time_base(None) == RunTimeBase(None) and demos_time_base(10) == RunTimeBase(10)
    with pytest.raises(dataclasses.FrozenInstanceError):
        RunTimeBase(5, 30.0).dataset_fps = 6
    one_line_error(ConversionError, lambda: trials_time_base(tm, 7, "map.yaml"), "map.yaml", "--fps 7", "30")
    one_line_error(ConversionError, lambda: demos_time_base(2.5), "--fps 2.5", "whole number")
    one_line_error(ConversionError, lambda: demos_time_base(0), "--fps 0", "positive whole number")


def test_the_run_spec_carries_the_time_base_and_typed_reader_options(bag, tmp_path):
    from gfvla_conversion.readers.timebase import RunTimeBase
    from gfvla_conversion.run.convert import build_run_spec
    from gfvla_conversion.run.run_spec import ConvertOptions, ReaderOptions, RunSpec

    spec = build_run_spec(
        ConvertOptions(
            "trials", [bag], tmp_path / "out", topic_map=RECIPE, fps=5, stamp_tolerance_s=0.02, progress=False
        )
    )
    assert spec.time_base == RunTimeBase(5, 30.0) and spec.dataset_spec().fps == 5
    assert spec.reader == ReaderOptions(topic_map=str(RECIPE.resolve()), stamp_tolerance_s=0.02)
    again = RunSpec.from_dict(spec.to_dict())
    assert (
        again.time_base == spec.time_base
        and again.reader == spec.reader
        and again.identity() == spec.identity()
    )


def test_the_fps_default_and_the_whole_number_check_are_written_once():
    """`fps or map.dataset_fps or map.fps` and the whole-number test of a rate live in timebase.py only."""
    import re

    root = Path(__file__).resolve().parents[2] / "conversion" / "gfvla_conversion"
    chain, whole = [], []
    for path in sorted(root.rglob("*.py")):
        text = path.read_text()
        if re.search(r"dataset_fps or \w+\.fps|or tm\.dataset_fps|or topic_map\.dataset_fps", text):
            chain.append(path.name)
        if re.search(r"fps [!=]= round\(|int\(\w*\.?fps\) != ", text):
            whole.append(path.name)
    assert chain == ["timebase.py"] and whole == ["timebase.py"]
