"""Camera extrinsics of converted trials: from the topic map, else from /tf_static, else unknown (never identity)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

import fixtures.bagmaker as bm
from fixtures.sources import TOPIC_MAP as RECIPE
from gfvla_conversion.readers import extrinsics
from gfvla_conversion.readers.trials import read_trial

# world -> table (a translation) -> camera_top (optical frame looking down); the oblique camera is not in the tree.
T_WORLD_TABLE = extrinsics.transform_of((0.5, -0.2, 0.0), Rotation.from_euler("z", 0.3).as_quat())
T_TABLE_TOP = extrinsics.transform_of(
    (0.0, 0.1, 0.9), Rotation.from_euler("xyz", (np.pi, 0.0, 0.1)).as_quat()
)


def _tf(parent: str, child: str, T: np.ndarray) -> dict:
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": parent},
        "child_frame_id": child,
        "transform": {
            "translation": dict(zip("xyz", T[:3, 3].tolist())),
            "rotation": dict(zip("xyzw", q.tolist())),
        },
    }


def _bag_with_tf_static(path, transforms):
    msgs = bm.trial_messages(1.0)
    msgs.insert(0, ("/tf_static", "tf2_msgs/msg/TFMessage", bm.T0_NS, {"transforms": transforms}))
    return bm.write_mcap(path, msgs)


def test_without_extrinsics_the_cameras_pose_is_unknown_not_identity(tmp_path):
    ep = read_trial(bm.write_trial(tmp_path / "t.mcap", duration=1.0), RECIPE)
    for cam in ("top", "oblique"):
        cal = ep.calibration[cam]
        assert cal.T_world_camera is None and cal.extrinsics == "unknown"
        with pytest.raises(Exception, match="unknown"):
            cal.world_from_camera(cam)


def test_extrinsics_from_tf_static_through_the_tree(tmp_path):
    # the chain is stored parent->child once and child->parent once: lookups must invert edges as needed
    T_top_table = np.linalg.inv(T_TABLE_TOP)
    bag = _bag_with_tf_static(
        tmp_path / "t.mcap", [_tf("world", "table", T_WORLD_TABLE), _tf("camera_top", "table", T_top_table)]
    )
    ep = read_trial(bag, RECIPE)
    top = ep.calibration["top"]
    assert top.extrinsics == "/tf_static"
    np.testing.assert_allclose(top.T_world_camera, T_WORLD_TABLE @ T_TABLE_TOP, atol=1e-9)
    obl = ep.calibration["oblique"]
    assert obl.T_world_camera is None and obl.extrinsics == "unknown"  # not reachable from the world frame


def test_the_topic_maps_extrinsics_win(tmp_path):
    doc = yaml.safe_load(RECIPE.read_text())
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.2, 0.7)
    doc["cameras"]["oblique"]["T_world_camera"] = T.tolist()
    recipe = tmp_path / "map.yaml"
    recipe.write_text(yaml.safe_dump(doc))
    bag = _bag_with_tf_static(tmp_path / "t.mcap", [_tf("world", "camera_oblique", T_WORLD_TABLE)])
    ep = read_trial(bag, recipe)
    assert ep.calibration["oblique"].extrinsics == "topic map"
    np.testing.assert_allclose(ep.calibration["oblique"].T_world_camera, T)


def test_lookup_of_an_unknown_frame_is_none():
    tfs = [extrinsics.StaticTransform("world", "a", np.eye(4))]
    assert extrinsics.lookup(tfs, "world", "b") is None
    np.testing.assert_allclose(extrinsics.lookup(tfs, "a", "world"), np.eye(4))
