"""read_trial on synthetic bags: SourceEpisode invariants and the known motions recovered on the grid."""

from pathlib import Path

import numpy as np
import pytest

import fixtures.bagmaker as bm
from gfvla_conversion.common.episode import DUAL_ARM_NAMES, SourceEpisode
from gfvla_conversion.readers.trials import read_trial

RECIPE = Path(__file__).resolve().parents[2] / "recipes" / "gfvla_sim_trials.yaml"
COL = {n: i for i, n in enumerate(DUAL_ARM_NAMES)}


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    return bm.write_trial(tmp_path_factory.mktemp("trial") / "trial.mcap")


@pytest.fixture(scope="module")
def episode(bag) -> SourceEpisode:
    return read_trial(bag, RECIPE)


def stamps(topic: str, mutate=None) -> np.ndarray:
    """Sensor times (s since T0) the bag maker wrote for a topic."""
    return np.array([(t - bm.T0_NS) / 1e9 for tp, _, t, _ in bm.trial_messages(mutate=mutate) if tp == topic])


def episode_start(shift: dict[str, float] | None = None) -> float:
    """The overlap start of the required non-command streams, as `span: common` defines it."""
    topics = [
        "/camera/top/image_raw/compressed",
        "/camera/oblique/image_raw/compressed",
        "/left_arm/ee_pose",
        "/right_arm/ee_pose",
        "/grippers/joint_states",
    ]
    return max(stamps(t)[0] + (shift or {}).get(t, 0.0) for t in topics)


def test_episode_shapes_and_dtypes(episode):
    n = episode.num_frames
    assert episode.kind == "trial" and episode.fps == 30.0 and episode.perception == "poses"
    assert n > 50
    assert np.array_equal(episode.timestamps, np.arange(n) / 30.0)  # exactly frame_index / fps
    assert episode.state.shape == (n, 14) and episode.state.dtype == np.float32
    assert episode.action.shape == (n, 14) and episode.action.dtype == np.float32
    assert np.isfinite(episode.state).all() and np.isfinite(episode.action).all()
    assert set(episode.cameras) == {"top", "oblique"}
    assert episode.instruction == "stack the red block on the blue block"
    assert len(episode.source_sha256) == 64
    tr = episode.tracks
    assert tr.num_frames == n and tr.fps == 30.0 and np.array_equal(tr.timestamp, episode.timestamps)
    assert [(e.name, e.kind) for e in tr.entities] == [
        ("left_gripper", "hand"),
        ("right_gripper", "hand"),
        ("block_a", "object"),
        ("block_b", "object"),
    ]
    assert tr.position.shape == (n, 4, 3) and tr.valid.shape == (n, 4)


def test_known_linear_motion_and_rotation_are_recovered(episode):
    t = episode_start() + episode.timestamps  # sensor time of each grid frame
    s = episode.state
    np.testing.assert_allclose(s[:, COL["left_x"]], 0.1 + 0.2 * t, atol=2e-6)
    np.testing.assert_allclose(s[:, COL["left_y"]], -0.05 + 0.1 * t, atol=2e-6)
    np.testing.assert_allclose(s[:, COL["left_yaw"]], 0.5 * t, atol=2e-6)  # slerp about a fixed axis is exact
    np.testing.assert_allclose(s[:, COL["right_x"]], -0.1 - 0.1 * t, atol=2e-6)
    np.testing.assert_allclose(s[:, COL["right_roll"]], 0.3 * t, atol=2e-6)
    np.testing.assert_allclose(s[:, COL["left_gripper"]], 1 - 0.25 * t, atol=2e-6)
    np.testing.assert_allclose(s[:, COL["right_gripper"]], 0.5, atol=1e-7)
    # The end effectors play the hands of the tracks.
    np.testing.assert_allclose(episode.tracks.position[:, 0, 0], s[:, COL["left_x"]], atol=1e-6)
    np.testing.assert_allclose(episode.tracks.orientation[:, 1, 0], s[:, COL["right_roll"]], atol=1e-6)


def test_commands_are_held(episode):
    t = episode_start() + episode.timestamps
    cmd_t = stamps("/left_arm/target_pose")
    last = np.clip(np.searchsorted(cmd_t, t, side="right") - 1, 0, None)
    np.testing.assert_allclose(episode.action[:, COL["left_x"]], 0.1 + 0.2 * (cmd_t[last] + 0.2), atol=2e-6)
    np.testing.assert_allclose(episode.action[:, COL["left_gripper"]], last % 2, atol=0)
    np.testing.assert_allclose(episode.action[:, COL["right_gripper"]], 1.0)


def test_nearest_image_is_the_right_frame(episode):
    t = episode_start() + episode.timestamps
    for cam in ("top", "oblique"):
        ts = stamps(f"/camera/{cam}/image_raw/compressed")
        want = np.argmin(np.abs(ts[None, :] - t[:, None]), axis=1)
        frames = list(episode.cameras[cam])
        assert len(frames) == len(episode.cameras[cam]) == episode.num_frames
        assert frames[0].shape == (bm.H, bm.W, 3) and frames[0].dtype == np.uint8
        grey = np.array([int(np.round(f.astype(float).mean())) for f in frames])
        np.testing.assert_allclose(grey, 4 * want % 256, atol=1)


def test_alignment_report(episode):
    by_topic = {a.topic: a for a in episode.alignment}
    top = by_topic["/camera/top/image_raw/compressed"]
    assert top.method == "nearest" and top.offset_s == 0.0 and top.worst_dt_s < 1 / 60 + 0.004
    ee = by_topic["/left_arm/ee_pose"]
    assert ee.method == "linear+slerp" and ee.samples == len(stamps("/left_arm/ee_pose"))
    assert ee.offset_s == pytest.approx(
        stamps("/left_arm/ee_pose")[0] - stamps("/camera/top/image_raw/compressed")[0]
    )
    assert 0.03 < ee.offset_s < 0.045 and ee.worst_dt_s <= 0.0061
    cmd = by_topic["/grippers/command"]
    assert cmd.method == "hold" and cmd.offset_s < 0 and cmd.worst_dt_s <= 0.2 + 1e-9


def test_objects_are_masked_over_a_lost_track(episode):
    t = episode_start() + episode.timestamps
    tr = episode.tracks
    a, b = tr.entity_index("block_a"), tr.entity_index("block_b")
    assert tr.valid[:, a].all()
    np.testing.assert_allclose(
        tr.position[:, a, 2], 0.02 + 0.01 * t, atol=1e-4
    )  # linear over jittered samples
    lost = (t > 0.84) & (t < 1.16)
    assert not tr.valid[lost, b].any() and np.isnan(tr.position[lost, b]).all()
    assert tr.valid[(t < 0.75) | (t > 1.25), b].all()
    assert episode.detection_rate["block_a"] == 1.0 and 0.6 < episode.detection_rate["block_b"] < 0.9


def test_calibration_and_metadata(episode):
    cal = episode.calibration["top"]
    assert (cal.width, cal.height, cal.fx, cal.cx, cal.cy) == (bm.W, bm.H, 20.0, 12.0, 8.0)
    md = episode.metadata
    assert md["success"] is True and md["seed"] == 3 and md["task"] == "tower_pair"
    assert md["events"][0]["kind"] == "grasp" and md["pose_error_6d"]["block_a"][0] == 0.001
    assert md["log_time_topics"] == []


def test_rosbag2_folder_with_two_split_files_matches_the_single_file(tmp_path, episode):
    folder = bm.write_rosbag2(tmp_path / "trial_bag", parts=2)
    assert sorted(p.name for p in folder.glob("*.mcap")) == ["part_1.mcap", "part_2.mcap"]
    ep = read_trial(folder, RECIPE)
    assert ep.num_frames == episode.num_frames
    np.testing.assert_array_equal(ep.state, episode.state)
    np.testing.assert_array_equal(ep.action, episode.action)
    np.testing.assert_array_equal(ep.cameras["top"].indices, episode.cameras["top"].indices)
    frames = list(ep.cameras["oblique"])
    ref = list(episode.cameras["oblique"])
    assert all(np.array_equal(x, y) for x, y in zip(frames, ref)) and len(frames) == len(ref)
    assert ep.metadata["success"] is True and ep.source == folder


def test_zero_header_stamps_fall_back_to_log_time(tmp_path):
    def zero(topic, k, t_ns, msg):
        if topic == "/left_arm/ee_pose":
            msg["header"]["stamp"] = {"sec": 0, "nanosec": 0}
        return t_ns, msg

    ep = read_trial(bm.write_trial(tmp_path / "zero.mcap", mutate=zero), RECIPE)
    assert ep.metadata["log_time_topics"] == ["/left_arm/ee_pose"]
    t = episode_start({"/left_arm/ee_pose": 0.002}) + ep.timestamps
    # Log time = sensor time + 2 ms of latency, so the recovered motion lags by 2 ms.
    np.testing.assert_allclose(ep.state[:, COL["left_x"]], 0.1 + 0.2 * (t - 0.002), atol=2e-6)


def test_frames_decode_lazily(episode):
    it = iter(episode.cameras["top"])
    first = next(it)
    assert first.shape == (bm.H, bm.W, 3)
    assert isinstance(episode.cameras["top"].indices, np.ndarray)


def test_units_mm_and_gripper_range(tmp_path, episode):
    def scale(tp, k, t_ns, msg):
        if tp == "/left_arm/ee_pose":
            p = msg["pose"]["position"]
            msg["pose"]["position"] = {a: 1000.0 * v for a, v in p.items()}
        if tp == "/grippers/joint_states":
            msg["position"] = [0.08 * v for v in msg["position"]]  # finger width in m, 0.08 = open
        return t_ns, msg

    import yaml

    from gfvla_conversion.readers.topic_map import topic_map_from_dict

    data = yaml.safe_load(RECIPE.read_text())
    data["state"]["poses"]["left"]["position_unit"] = "mm"
    data["state"]["joints"][0]["range"] = [0.0, 0.08]
    ep = read_trial(bm.write_trial(tmp_path / "mm.mcap", mutate=scale), topic_map_from_dict(data, "mm.yaml"))
    np.testing.assert_allclose(ep.state, episode.state, atol=2e-6)


def test_raw_image_topic_is_rgb(tmp_path):
    import yaml

    from gfvla_conversion.readers.topic_map import topic_map_from_dict

    bgr = np.zeros((bm.H, bm.W, 3), np.uint8)
    bgr[..., 0], bgr[..., 2] = 200, 10  # blue-ish in BGR order
    msgs = [m for m in bm.trial_messages() if m[0] != "/camera/oblique/image_raw/compressed"]
    for _tp, _ty, t, _m in [m for m in msgs if m[0] == "/camera/top/image_raw/compressed"]:
        msgs.append(
            (
                "/camera/raw/image_raw",
                "sensor_msgs/msg/Image",
                t + 1000,
                {
                    "header": {"stamp": {"sec": (t + 1000) // 10**9, "nanosec": (t + 1000) % 10**9}},
                    "height": bm.H,
                    "width": bm.W,
                    "encoding": "bgr8",
                    "step": bm.W * 3,
                    "data": bgr.tobytes(),
                },
            )
        )
    bag = bm.write_mcap(tmp_path / "raw.mcap", sorted(msgs, key=lambda m: m[2]))
    data = yaml.safe_load(RECIPE.read_text())
    data["cameras"] = {"top": data["cameras"]["top"], "raw": {"topic": "/camera/raw/image_raw"}}
    ep = read_trial(bag, topic_map_from_dict(data, "raw.yaml"))
    frames = list(ep.cameras["raw"])
    assert len(frames) == ep.num_frames and frames[0].shape == (bm.H, bm.W, 3)
    assert frames[0][0, 0].tolist() == [10, 0, 200]


def test_listed_object_absent_from_the_bag_is_masked(bag):
    import yaml

    from gfvla_conversion.readers.topic_map import topic_map_from_dict

    data = yaml.safe_load(RECIPE.read_text())
    data["entities"]["objects"] = [
        {"id": "block_z", "label": "green block", "topic": "/objects/block_z/pose"}
    ]
    ep = read_trial(bag, topic_map_from_dict(data, "z.yaml"))
    assert ep.tracks.names == ["left_gripper", "right_gripper", "block_z", "block_a", "block_b"]
    z = ep.tracks.entity_index("block_z")
    assert not ep.tracks.valid[:, z].any() and ep.metadata["objects_absent"] == ["block_z"]
    assert ep.detection_rate["block_z"] == 0.0


def test_read_source_decodes_the_cameras_ahead_with_the_same_frames(bag, episode, monkeypatch):
    from gfvla_conversion.readers import demo_frames
    from gfvla_conversion.readers.timebase import RunTimeBase
    from gfvla_conversion.run.run_spec import ReaderOptions
    from gfvla_conversion.run.sources import read_source

    reader, time_base = ReaderOptions(topic_map=str(RECIPE)), RunTimeBase(30, 30.0)
    lazy = {name: [f.copy() for f in cam] for name, cam in episode.cameras.items()}
    ahead = read_source("trials", bag, reader, time_base)
    assert set(ahead.cameras) == set(lazy)
    for name, cam in ahead.cameras.items():
        assert isinstance(cam, demo_frames.KeptFrames) and cam.kept  # decoded in the reading thread
        frames = list(cam)
        assert len(frames) == len(lazy[name]) and all(
            np.array_equal(a, b) for a, b in zip(frames, lazy[name])
        )
    assert demo_frames.FRAME_BUDGET.used == 0  # handed over and released
    monkeypatch.setattr(demo_frames.FRAME_BUDGET, "limit", 0)  # no room: the writer decodes from the bag
    lazy_again = read_source("trials", bag, reader, time_base)
    assert all(not isinstance(c, demo_frames.KeptFrames) or not c.kept for c in lazy_again.cameras.values())
    for name, cam in lazy_again.cameras.items():
        assert all(np.array_equal(a, b) for a, b in zip(cam, lazy[name]))


@pytest.mark.parametrize("cap", [0, 1500], ids=["none-kept", "over-the-cap"])
def test_camera_frames_are_the_same_from_the_kept_messages_and_from_the_bag(bag, episode, monkeypatch, cap):
    import gfvla_conversion.readers.trials as trials

    assert all(cam.kept is not None for cam in episode.cameras.values())  # the default keeps this bag's JPEGs
    monkeypatch.setattr(trials, "KEEP_COMPRESSED_BYTES", cap)  # nothing (or not all) fits: read the bag again
    again = read_trial(bag, RECIPE)
    assert all(cam.kept is None for cam in again.cameras.values())
    for name, cam in episode.cameras.items():
        kept_frames, bag_frames = list(cam), list(again.cameras[name])
        assert len(kept_frames) == len(bag_frames) == episode.num_frames
        assert all(np.array_equal(a, b) for a, b in zip(kept_frames, bag_frames))
