"""read_demo: folder layout, lazy cameras, 14-D state/action, imported tracks, and one-line errors."""

from __future__ import annotations

import gc
import json
import shutil

import numpy as np
import pytest

from gfvla_conversion.common.episode import DUAL_ARM_NAMES
from gfvla_conversion.perception.report import perception_report
from gfvla_conversion.perception.synthetic import default_scene, write_demo
from gfvla_conversion.readers.demo_frames import FRAME_BUDGET, DepthFrames, VideoFrames
from gfvla_conversion.readers.demo_state import UNKNOWN_GRIPPER, demo_hand_state
from gfvla_conversion.readers.demos import read_demo
from gfvla_conversion.readers.timebase import RunTimeBase
from gfvla_conversion.run.run_spec import ReaderOptions
from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import Entity, make_tracks, read_tracks, write_tracks


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return write_demo(default_scene(num_frames=24, seed=3), tmp_path_factory.mktemp("demos") / "demo_000000")


@pytest.fixture()
def copy(demo, tmp_path):
    dst = tmp_path / demo.name
    shutil.copytree(demo, dst)
    return dst


def test_episode_shape_and_lazy_cameras(demo):
    ep = read_demo(demo, "aruco")
    assert ep.kind == "demo" and ep.perception == "aruco" and ep.num_frames == 24 and ep.fps == 30.0
    assert ep.instruction == "stack the red cube"
    assert np.allclose(ep.timestamps, np.arange(24) / 30.0)
    assert isinstance(ep.cameras["top"].source, VideoFrames)  # lazy: decoded only when iterated
    frames = list(ep.cameras["top"])
    assert len(frames) == 24 and frames[0].shape == (480, 640, 3) and frames[0].dtype == np.uint8
    d = next(iter(ep.depth["top"]))
    assert d.dtype == np.uint16 and d.shape == (480, 640)
    assert ep.calibration["top"].fx == 600.0
    assert len(ep.source_sha256) == 64 and ep.source_sha256 == read_demo(demo, "aruco").source_sha256
    assert ep.state.shape == ep.action.shape == (24, len(DUAL_ARM_NAMES)) and ep.state.dtype == np.float32


def test_frames_perception_decoded_are_the_writers(demo):
    """The aruco back-end's pass is kept: the next pass (the writer's) gets a fresh decode's frames without one."""
    ep = read_demo(demo, "aruco")
    assert all(s.kept for s in (*ep.cameras.values(), *ep.depth.values()))
    rgb = VideoFrames.open(demo / "cameras" / "top" / "rgb.mp4", 24)
    depth = DepthFrames.open(demo / "cameras" / "top" / "depth", 24)
    decode = ep.cameras["top"].source._decode
    ep.cameras["top"].source._decode = lambda: pytest.fail("the writer's pass decoded the video again")
    assert all(np.array_equal(a, b) for a, b in zip(ep.cameras["top"], rgb, strict=True))
    assert all(np.array_equal(a, b) for a, b in zip(ep.depth["top"], depth, strict=True))
    ep.cameras["top"].source._decode = decode
    assert not ep.cameras["top"].kept and len(list(ep.cameras["top"])) == 24  # released; a later pass decodes
    del ep
    gc.collect()
    assert FRAME_BUDGET.used == 0


def test_state_is_the_hands_and_action_the_next_state(demo):
    ep = read_demo(demo, "aruco")
    gt = read_tracks(demo / "ground_truth" / "tracks.parquet")
    left, right = gt.entity_index("left_hand"), gt.entity_index("right_hand")
    assert np.allclose(ep.state[:, 0:3], gt.position[:, left], atol=0.005)
    assert np.allclose(ep.state[:, 7:10], gt.position[:, right], atol=0.005)
    assert np.all(ep.state[:, [6, 13]] == UNKNOWN_GRIPPER)  # aruco sees no openness
    assert np.array_equal(ep.action[:-1], ep.state[1:]) and np.array_equal(ep.action[-1], ep.state[-1])
    assert ep.metadata["hand_entities"] == ("left_hand", "right_hand")


def test_masked_hand_frames_hold_the_last_valid_pose():
    t = 6
    pos = np.arange(t * 2 * 3, dtype=float).reshape(t, 2, 3) / 100
    valid = np.ones((t, 2), dtype=bool)
    valid[[0, 3, 4], 0] = False
    valid[:, 1] = False  # right hand never seen
    tr = make_tracks(
        [Entity("left_hand", "hand", "hand"), Entity("right_hand", "hand", "hand")], pos, 30.0, valid=valid
    )
    opn = {"left_hand": np.array([np.nan, 1.0, 0.2, 0.9, np.nan, 0.0])}
    hs = demo_hand_state(tr, opn)
    assert np.all(np.isfinite(hs.state))
    assert np.allclose(hs.state[0, :3], pos[1, 0])  # before the first detection: the first valid pose
    assert np.allclose(hs.state[3, :3], pos[2, 0]) and np.allclose(hs.state[4, :3], pos[2, 0])
    assert np.allclose(hs.state[:, 6], [1.0, 1.0, 0.2, 0.2, 0.2, 0.0])  # openness held like the pose
    assert np.all(hs.state[:, 7:13] == 0) and np.all(hs.state[:, 13] == UNKNOWN_GRIPPER)
    assert np.array_equal(hs.hand_valid[:, 0], valid[:, 0]) and not hs.hand_valid[:, 1].any()


def test_image_folder_rgb(tmp_path):
    folder = write_demo(default_scene(num_frames=6, seed=4), tmp_path / "d", video=False)
    ep = read_demo(folder, "aruco")
    assert len(list(ep.cameras["top"])) == 6 and min(ep.detection_rate.values()) == 1.0


def test_imported_tracks_reproduce_ground_truth(copy):
    gt = read_tracks(copy / "ground_truth" / "tracks.parquet")
    valid = gt.valid.copy()
    valid[5:9, 2] = False
    tr = make_tracks(gt.entities, np.nan_to_num(gt.position), gt.fps, np.nan_to_num(gt.orientation), valid)
    write_tracks(tr, copy / "tracks.parquet")
    ep = read_demo(copy, "tracks")
    rep = perception_report(ep, gt)
    assert rep.entities["red_cube"].detection_rate == pytest.approx(20 / 24)
    assert max(e.median_position_error_m for e in rep.entities.values()) < 1e-9
    # The same tracks at 15 fps with time alignment: resampled onto the 30 fps video.
    half = make_tracks(gt.entities, gt.position[::2], 15.0, gt.orientation[::2])
    write_tracks(half, copy / "tracks.parquet")
    with pytest.raises(GfvlaError, match="align='timestamp'"):
        read_demo(copy, "tracks")
    ep = read_demo(copy, "tracks", backend_options={"tracks": {"align": "timestamp"}})
    assert perception_report(ep, gt).entities["left_hand"].median_position_error_m < 0.002


def test_combined_back_ends_merge_entities(copy):
    gt = read_tracks(copy / "ground_truth" / "tracks.parquet")
    j = gt.entity_index("left_hand")
    write_tracks(
        make_tracks([gt.entities[j]], gt.position[:, [j]] + 1.0, gt.fps, gt.orientation[:, [j]]),
        copy / "tracks.parquet",
    )
    ep = read_demo(copy, "tracks+aruco")
    assert ep.perception == "tracks+aruco" and ep.tracks.names == ["left_hand", "right_hand", "red_cube"]
    assert np.allclose(ep.tracks.position[:, 0], gt.position[:, j] + 1.0)  # the first back-end's track wins


def _break_video(folder):
    p = folder / "cameras/top/rgb.mp4"
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 3])
    return "rgb.mp4"


def _drop_depth_frame(folder):
    (folder / "cameras/top/depth/000003.png").unlink()
    return "depth"


def _drop(name):
    def f(folder):
        (folder / name).unlink()
        return name.split("/")[-1]

    return f


def _meta(**kw):
    def f(folder):
        meta = json.loads((folder / "meta.json").read_text())
        meta.update(kw)
        (folder / "meta.json").write_text(json.dumps(meta))
        return "meta.json"

    return f


@pytest.mark.parametrize(
    "damage, backend, fix",
    [
        (_break_video, "aruco", "truncated|cannot be opened|damaged"),
        (_drop_depth_frame, "aruco", "depth frames but the video has 24"),
        (_drop("cameras/top/calibration.json"), "aruco", "no calibration.json"),
        (_drop("markers.yaml"), "aruco", "needs markers.yaml"),
        (_drop("meta.json"), "aruco", "missing"),
        (_meta(num_frames=30), "aruco", "truncated"),
        (_meta(fps=0), "aruco", "positive number 'fps'"),
        (lambda f: "", "kalman", "unknown perception back-end"),
        (lambda f: "", "tracks", "no tracks.parquet"),
        (lambda f: "", "sam2", "no prompts|no checkpoint"),
    ],
)
@pytest.mark.parametrize("ahead", [False, True], ids=["decoded-by-perception", "decoded-ahead"])
def test_user_errors_are_one_line(copy, damage, backend, fix, ahead):
    name = damage(copy)
    used = FRAME_BUDGET.used
    with pytest.raises(GfvlaError, match=fix) as err:
        read_demo(copy, backend, wait_while_decoding=(lambda: None) if ahead else None)
    msg = str(err.value)
    assert "\n" not in msg and name in msg
    assert FRAME_BUDGET.used == used  # nothing of the bad source is kept


def test_frames_decoded_ahead_give_the_same_episode_and_decode_during_the_wait(demo, monkeypatch):
    """`wait_while_decoding` (the wait for torch's import) is called while the streams decode in the
    background; the episode, its tracks and the writer's frames are those of perception decoding them itself."""
    import threading

    from gfvla_conversion.readers import demo_frames

    decoded_by: list[str] = []
    read_depth = demo_frames._read_depth
    monkeypatch.setattr(
        demo_frames,
        "_read_depth",
        lambda p: decoded_by.append(threading.current_thread().name) or read_depth(p),
    )

    def wait():
        for _ in range(1000):  # up to 10 s for the first depth frames to be decoded behind this wait
            if len(decoded_by) > 2:
                return
            threading.Event().wait(0.01)
        pytest.fail("nothing was decoded while waiting")

    ahead = read_demo(demo, "aruco", wait_while_decoding=wait)
    assert "gfvla-keep-frames" in decoded_by
    plain = read_demo(demo, "aruco")
    assert np.array_equal(ahead.tracks.position, plain.tracks.position, equal_nan=True)
    assert np.array_equal(ahead.tracks.orientation, plain.tracks.orientation, equal_nan=True)
    assert (
        np.array_equal(ahead.tracks.valid, plain.tracks.valid)
        and ahead.detection_rate == plain.detection_rate
    )
    assert all(s.kept for s in (*ahead.cameras.values(), *ahead.depth.values()))
    for a, b in ((ahead.cameras["top"], plain.cameras["top"]), (ahead.depth["top"], plain.depth["top"])):
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("pending", [True, False])
def test_a_demo_is_decoded_ahead_only_while_torch_is_being_imported(demo, monkeypatch, pending):
    from gfvla_conversion.readers import demos
    from gfvla_conversion.run import sources

    got = {}
    monkeypatch.setattr(sources, "torch_pending", lambda: pending)
    monkeypatch.setattr(demos, "read_demo", lambda *a, **k: got.update(k) or "episode")
    assert sources.read_source("demos", demo, ReaderOptions(backend="aruco"), RunTimeBase(None)) == "episode"
    assert (
        (got["wait_while_decoding"] is sources.wait_for_torch)
        if pending
        else got["wait_while_decoding"] is None
    )
