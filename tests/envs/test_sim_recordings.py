"""Raw recordings hold what docs/raw_formats.md promises: demo folders open with av/cv2/the tracks and graph
readers, trials open with mcap and carry the documented topics, rates, jittered clocks and metadata."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gfvla_cli.main import main as gfvla

REPO = Path(__file__).resolve().parents[2]

SIZE = ["--width", "160", "--height", "120"]


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("demos") / "out"
    assert (
        gfvla(
            [
                "sim",
                "record-demos",
                "--task",
                "letter_V",
                "--episodes",
                "1",
                "--seed",
                "3",
                "--out",
                str(out),
                *SIZE,
            ]
        )
        == 0
    )
    return out


@pytest.fixture(scope="module")
def trials(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("trials") / "out"
    assert (
        gfvla(["sim", "record-trials", "--task", "shape_cube", "--episodes", "1", "--out", str(out), *SIZE])
        == 0
    )
    return out


def test_demo_folder_layout_and_media(demos):
    import av
    import cv2
    import yaml

    d = demos / "demo_000000"
    meta = json.loads((d / "meta.json").read_text())
    assert meta["format"] == "gfvla.demo/1" and meta["fps"] == 30.0 and meta["cameras"] == ["top", "oblique"]
    assert (
        (d / "instruction.txt").read_text().strip()
        == meta["instruction"]
        == "Build the letter V with the blocks."
    )
    n = meta["num_frames"]
    assert n > 150
    for cam in meta["cameras"]:
        with av.open(str(d / "cameras" / cam / "rgb.mp4")) as c:
            s = c.streams.video[0]
            assert s.codec_context.name == "h264" and s.format.name == "yuv420p"
            frames = [f for f in c.decode(video=0)]
            assert len(frames) == n and frames[0].width == 160 and frames[0].height == 120
            assert abs(float(s.average_rate) - 30.0) < 1e-6
        cal = json.loads((d / "cameras" / cam / "calibration.json").read_text())
        assert {
            "width",
            "height",
            "fx",
            "fy",
            "cx",
            "cy",
            "distortion",
            "T_world_camera",
            "depth_scale_m",
        } <= set(cal)
        assert np.allclose(np.array(cal["T_world_camera"])[3], [0, 0, 0, 1])
    depth = sorted((d / "cameras" / "top" / "depth").glob("*.png"))
    assert len(depth) == n and depth[0].name == "000000.png"
    img = cv2.imread(str(depth[0]), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint16 and img.shape == (120, 160) and 850 < np.median(img) < 1000  # table ~0.95 m
    markers = yaml.safe_load((d / "markers.yaml").read_text())
    assert markers["dictionary"] == "DICT_4X4_100"
    ents = {m["entity"] for m in markers["markers"]}
    assert {"left_hand", "right_hand"} <= ents and all(
        np.array(m["T_entity_marker"]).shape == (4, 4) for m in markers["markers"]
    )


def test_demo_ground_truth_is_consistent(demos):
    from gfvla_data.scene_graph import read_graphs_jsonl, validate_graph_dict
    from gfvla_data.tracks import read_tracks

    d = demos / "demo_000000"
    n = json.loads((d / "meta.json").read_text())["num_frames"]
    gt = d / "ground_truth"
    tracks = read_tracks(gt / "tracks.parquet")
    assert tracks.num_frames == n and abs(tracks.fps - 30.0) < 1e-6
    assert [e.name for e in tracks.entities][:2] == ["left_hand", "right_hand"]
    assert {e.label for e in tracks.entities if e.kind == "object"} <= {"cube", "cuboid", "prism"}
    graphs = read_graphs_jsonl(gt / "graphs.jsonl")
    assert len(graphs) == n
    for line in (gt / "graphs.jsonl").read_text().splitlines()[:: max(1, n // 10)]:
        validate_graph_dict(json.loads(line))
    seg = json.loads((gt / "segments.json").read_text())
    plan = json.loads((gt / "plan.json").read_text())
    hands = json.loads((gt / "hands.json").read_text())
    assert len(seg["subtasks"]) == 3 and len(plan["steps"]) == 6 and len(hands["steps"]) == 3
    assert [s["node"] for s in plan["steps"]] == ["PickObjDual", "PlaceObjDual"] * 3
    for s, h in zip(seg["subtasks"], hands["steps"]):
        assert s["hand"] == h["hand"] and s["object"] == h["object"]
        assert s["relation_sequence"][0] == "coupled_motion" and "docked" in s["relation_sequence"]
        coupled = [
            g.frame_index for g in graphs if (s["hand"], s["object"], "coupled_motion") in g.edge_set()
        ]
        assert coupled and coupled[0] == s["start_frame"] and coupled[-1] < s["end_frame"]
        # While carried, the block moves with the hand (the relation follows the physics, not just the script).
        hi, bi = tracks.entity_index(s["hand"]), tracks.entity_index(s["object"])
        mid = coupled[len(coupled) // 2]
        rel0 = tracks.position[coupled[2], bi] - tracks.position[coupled[2], hi]
        rel1 = tracks.position[mid, bi] - tracks.position[mid, hi]
        assert (
            np.linalg.norm(rel1 - rel0) < 0.01
            and np.linalg.norm(tracks.position[mid, bi] - tracks.position[coupled[0], bi]) > 0.02
        )
    # The later letter strokes are placed next to the earlier ones: E-OO appears; no hand edge outside segments.
    assert any(e.relation == "e_oo" for g in graphs for e in g.edges)


def test_demo_truth_relates_a_block_to_one_other_block_per_frame(demos):
    """As in the paper's graph (and the synthetic truth): per frame a manipulated block has at most one OO
    relation; E-OO is with the block its slot relates to, T-OO with the nearest other block."""
    from gfvla_data.scene_graph import read_graphs_jsonl
    from gfvla_data.tracks import read_tracks

    gt = demos / "demo_000000" / "ground_truth"
    graphs = read_graphs_jsonl(gt / "graphs.jsonl")
    tracks = read_tracks(gt / "tracks.parquet")
    seg = json.loads((gt / "segments.json").read_text())
    target = {s["object"]: s["target"] for s in seg["subtasks"]}
    blocks = [e.name for e in tracks.entities if e.kind == "object"]
    t_oo = 0
    for g in graphs:
        oo = [e for e in g.edges if e.relation in ("e_oo", "t_oo")]
        assert len({e.source for e in oo}) == len(oo), f"frame {g.frame_index}: {oo}"
        for e in oo:
            if e.relation == "e_oo":
                assert e.target == target[e.source]
            else:
                t_oo += 1
                p = tracks.position[g.frame_index]
                d = {
                    b: np.linalg.norm(p[tracks.entity_index(b)] - p[tracks.entity_index(e.source)])
                    for b in blocks
                    if b != e.source
                }
                assert e.target == min(d, key=d.get) and d[e.target] <= 0.2
    assert t_oo > 0


def test_trial_mcap_topics_rates_clocks_metadata(trials):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = trials / "trial_000000.mcap"
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        types = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        counts = {c.topic: summary.statistics.channel_message_counts[c.id] for c in summary.channels.values()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        stamps: dict[str, list[float]] = {}
        for _, ch, _, msg in reader.iter_decoded_messages(
            topics=[
                "/left_arm/ee_pose",
                "/camera/top/image_raw/compressed",
                "/grippers/joint_states",
                "/instruction",
            ]
        ):
            if ch.topic == "/instruction":
                instruction = msg.data
                continue
            stamps.setdefault(ch.topic, []).append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            if ch.topic == "/grippers/joint_states":
                assert list(msg.name) == ["left_gripper", "right_gripper"]
                assert all(0.0 <= p <= 1.0 for p in msg.position)
            if ch.topic == "/camera/top/image_raw/compressed" and len(stamps[ch.topic]) == 1:
                assert msg.format == "jpeg" and bytes(msg.data[:2]) == b"\xff\xd8"
    expected = {
        "/camera/top/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
        "/camera/oblique/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
        "/camera/top/camera_info": "sensor_msgs/msg/CameraInfo",
        "/left_arm/ee_pose": "geometry_msgs/msg/PoseStamped",
        "/right_arm/ee_pose": "geometry_msgs/msg/PoseStamped",
        "/left_arm/target_pose": "geometry_msgs/msg/PoseStamped",
        "/right_arm/target_pose": "geometry_msgs/msg/PoseStamped",
        "/grippers/joint_states": "sensor_msgs/msg/JointState",
        "/grippers/command": "sensor_msgs/msg/JointState",
        "/objects/red_cube/pose": "geometry_msgs/msg/PoseStamped",
        "/instruction": "std_msgs/msg/String",
        "/tf_static": "tf2_msgs/msg/TFMessage",
    }
    for topic, typ in expected.items():
        assert types.get(topic) == typ, topic
    assert instruction.startswith("Pick up the square block")
    dur = stamps["/left_arm/ee_pose"][-1] - stamps["/left_arm/ee_pose"][0]
    assert counts["/left_arm/ee_pose"] / dur >= 95 and counts["/grippers/joint_states"] / dur >= 95
    assert 27 <= counts["/camera/top/image_raw/compressed"] / dur <= 33
    assert 4 <= counts["/grippers/command"] / dur <= 6
    # Clock jitter: periods vary, and streams start at different offsets.
    dt = np.diff(stamps["/left_arm/ee_pose"])
    assert dt.std() > 1e-4 and abs(np.median(dt) - 0.01) < 0.002
    assert abs(stamps["/camera/top/image_raw/compressed"][0] - stamps["/left_arm/ee_pose"][0]) > 1e-4
    m = meta["gfvla_trial"]
    assert m["task"] == "shape_cube" and m["seed"] == "0" and m["success"] == "true"
    events = json.loads(m["events"])
    assert {e["kind"] for e in events} == {"grasp", "place"} and all(
        {"t", "arm", "object", "success"} <= set(e) for e in events
    )
    assert json.loads(m["pose_error_6d"])[0]["object"] == "red_cube"


def test_output_dir_exists_and_bad_inputs_are_one_line_errors(tmp_path, capsys):
    out = tmp_path / "x"
    out.mkdir()
    assert gfvla(["sim", "record-demos", "--task", "letter_L", "--out", str(out), *SIZE]) == 2
    assert gfvla(["sim", "record-trials", "--task", "letter_Z", "--out", str(tmp_path / "y"), *SIZE]) == 2
    assert gfvla(["sim", "eval-expert", "--task", "letter_L", "--episodes", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 3 and "already exists" in err[0] and "unknown task" in err[1] and "--episodes 0" in err[2]
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x"]  # nothing half-written


def test_eval_expert_prints_one_json_line(capsys):
    assert gfvla(["sim", "eval-expert", "--task", "single_hand_move", "--episodes", "2"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    res = json.loads(out[-1])
    assert res["task"] == "single_hand_move" and res["episodes"] == 2 and res["success_rate"] == 1.0


def test_missing_render_backend_is_one_line_error(tmp_path):
    import os
    import subprocess
    import sys

    env = {**os.environ, "MUJOCO_GL": "nonexistent_backend"}
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gfvla_cli",
            "sim",
            "record-demos",
            "--task",
            "single_hand_move",
            "--out",
            str(tmp_path / "d"),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "MUJOCO_GL" in r.stderr
    assert not any(tmp_path.iterdir())


def test_same_seed_same_demo(tmp_path):
    """Per-seed determinism of the demonstrator and its physics (same MuJoCo version)."""
    import pandas as pd

    for name in ("a", "b"):
        assert (
            gfvla(
                [
                    "sim",
                    "record-demos",
                    "--task",
                    "single_hand_move",
                    "--seed",
                    "11",
                    "--no-depth",
                    "--width",
                    "32",
                    "--height",
                    "24",
                    "--out",
                    str(tmp_path / name),
                ]
            )
            == 0
        )
    ta = pd.read_parquet(tmp_path / "a" / "demo_000000" / "ground_truth" / "tracks.parquet")
    tb = pd.read_parquet(tmp_path / "b" / "demo_000000" / "ground_truth" / "tracks.parquet")
    pd.testing.assert_frame_equal(ta, tb)
    ga = (tmp_path / "a" / "demo_000000" / "ground_truth" / "graphs.jsonl").read_text()
    assert ga == (tmp_path / "b" / "demo_000000" / "ground_truth" / "graphs.jsonl").read_text()


def test_trials_carry_the_cameras_extrinsics_on_tf_static(trials):
    from gfvla_conversion.readers.trials import read_trial
    from lerobot_env_gfvla.tasks import make_layout

    ep = read_trial(trials / "trial_000000.mcap", REPO / "recipes" / "gfvla_sim_trials.yaml")
    layout = make_layout("shape_cube", seed=0)
    for cam in layout.cameras:
        cal = ep.calibration[cam.name]
        assert cal.extrinsics == "/tf_static"
        assert np.allclose(cal.T_world_camera, cam.T_world_camera(), atol=1e-6)
