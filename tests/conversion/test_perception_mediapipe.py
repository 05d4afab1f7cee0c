"""MediaPipe back-end: hand pose geometry (no model needed) and a real hand video (needs the set-up bundle)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_dir
from scipy.spatial.transform import Rotation

from gfvla_conversion.common.episode import CameraCalibration
from gfvla_conversion.perception import PerceptionInput, create_backend
from gfvla_conversion.perception.mediapipe_hands import MediaPipeHandsBackend, default_bundle
from gfvla_conversion.readers.demo_frames import VideoFrames
from gfvla_data.errors import GfvlaError

REAL_VIDEO = shared_dir() / "fixtures" / "real" / "human_hand_video.mp4"


def _hand(width=0.067):
    """21 hand-centred landmarks of a flat open hand (metres), palm width = `width` between 5 and 17."""
    pts = np.zeros((21, 3))
    pts[0] = [0, -0.05, 0]
    for f, x in enumerate(np.linspace(width / 2, -width / 2, 4)):  # knuckles 5 9 13 17, index to pinky
        for k in range(4):
            pts[5 + 4 * f + k] = [x, 0.03 + 0.025 * k, 0.002 * k]
    pts[1:5] = [[0.03 + 0.01 * k, -0.03 + 0.012 * k, 0] for k in range(4)]
    return pts


def test_hand_pose_recovers_a_known_pose_with_and_without_depth():
    calib = CameraCalibration(640, 480, 600, 600, 319.5, 239.5)
    world = _hand()
    R = Rotation.from_euler("xyz", [0.3, -0.2, 0.8]).as_matrix()
    t = np.array([0.05, -0.02, 0.6])
    cam = world @ R.T + t
    px = cam[:, :2] / cam[:, 2:] * 600 + [319.5, 239.5]
    be = MediaPipeHandsBackend()
    T = be.hand_pose(px, world * 1.1, calib, None)  # MediaPipe's scale is normalised to palm_width_m
    palm = world[[0, 5, 9, 13, 17]].mean(axis=0) @ R.T + t
    assert np.linalg.norm(T[:3, 3] - palm) < 1e-3
    assert np.allclose(T[:3, 1], R @ (world[9] - world[0]) / np.linalg.norm(world[9] - world[0]), atol=1e-3)
    # A hand 20 % larger than assumed: without depth the range is off by ~20 %, depth fixes it.
    big = _hand(0.067 * 1.2)
    cam = big @ R.T + t
    px = cam[:, :2] / cam[:, 2:] * 600 + [319.5, 239.5]
    palm = big[[0, 5, 9, 13, 17]].mean(axis=0) @ R.T + t
    off = be.hand_pose(px, big, calib, None)[:3, 3]
    assert abs(off[2] / palm[2] - 1 / 1.2) < 0.02
    depth = np.full((480, 640), palm[2])
    fixed = be.hand_pose(px, big, calib, depth)[:3, 3]
    assert np.linalg.norm(fixed - palm) < 0.005


def test_openness_separates_fist_from_open_hand():
    be = MediaPipeHandsBackend()
    open_hand = _hand()
    fist = open_hand.copy()
    fist[[8, 12, 16, 20]] = fist[[5, 9, 13, 17]] + [0, 0, -0.02]
    assert be.openness(open_hand) > 0.8 and be.openness(fist) < 0.2


def test_missing_bundle_is_a_clear_error(tmp_path):
    be = create_backend(
        "mediapipe", {"mediapipe": {"model_path": str(tmp_path / "none.task"), "default_fov_deg": 60}}
    )
    frames = [np.zeros((48, 64, 3), np.uint8)]

    class Frames(list):
        height, width = 48, 64

    with pytest.raises(GfvlaError, match="setup_mediapipe.sh"):
        be.detect(PerceptionInput(tmp_path, 30.0, 1, {"cam": Frames(frames)}))
    with pytest.raises(GfvlaError, match="no calibration.json"):
        create_backend("mediapipe").detect(PerceptionInput(tmp_path, 30.0, 1, {"cam": Frames(frames)}))


@pytest.mark.skipif(
    not default_bundle().is_file(),
    reason="hand landmarker bundle not assembled: run scripts/setup_mediapipe.sh (set-up does)",
)
@pytest.mark.skipif(not REAL_VIDEO.exists(), reason="shared/fixtures/real/human_hand_video.mp4 not present")
def test_real_hand_video_detects_the_hand_on_most_frames():
    video = VideoFrames.open(REAL_VIDEO)
    n = 90  # 3 s of the 621-frame video keeps the test short
    video.expected = n
    be = create_backend("mediapipe", {"mediapipe": {"default_fov_deg": 60}})
    det = be.detect(PerceptionInput(REAL_VIDEO, 30.0, n, {"cam": video}))
    rate = det.tracks.valid.mean(axis=0)
    assert rate.max() >= 0.9, rate  # one hand, seen nearly always
    k = int(np.argmax(rate))
    assert rate[1 - k] < 0.1  # and labelled consistently
    seen = det.tracks.valid[:, k]
    z = det.tracks.position[seen, k, 2]
    assert np.all((z > 0.2) & (z < 2.0))  # an arm's length from the camera (camera frame: no calibration)
    op = det.openness[det.tracks.names[k]][seen]
    assert np.all((op >= 0) & (op <= 1)) and np.median(op) > 0.3  # the hand is mostly open in this clip
    assert np.all(det.tracks.confidence[seen, k] > 0.5)
