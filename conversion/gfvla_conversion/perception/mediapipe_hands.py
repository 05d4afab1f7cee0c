"""MediaPipe back-end: both hands' 6D pose and openness from MediaPipe Tasks' HandLandmarker (VIDEO mode).

Needs the hand landmarker bundle that `scripts/setup_mediapipe.sh` assembles (into `.venv/share/gfvla/`); no
network at run time. Per frame and hand:

- handedness -> `left_hand` / `right_hand`. MediaPipe Tasks (>= 0.10.15) labels the true hand for an ordinary
  (not mirrored) camera image; for a selfie-style mirrored video pass `mirrored=True` to swap the labels. Two
  detections with one label keep the more confident one.
- 3D: the hand's world landmarks (metric, hand-centred) are scaled so that the index-to-pinky knuckle distance
  (landmarks 5-17) equals `palm_width_m` (default 0.067 m, the median MediaPipe itself reports on an adult hand;
  set your demonstrator's own), then `solvePnP` against the image landmarks gives the hand's rotation and its
  position in the camera frame. Without depth the range is therefore only as right as the assumed hand size
  (10 % off in size = 10 % off in range). With depth (registered to RGB), the median depth around the palm centre
  replaces the range along the palm centre's viewing ray (it measures the palm's surface, ~1 cm in front of the
  knuckle plane).
- pose: origin at the palm centre (mean of wrist and the four finger knuckles, landmarks 0 5 9 13 17); y from the
  wrist to the middle knuckle, x from the pinky knuckle towards the index knuckle (orthogonalised), z = x × y.
- openness in [0, 1] (1 = open): mean distance of the four fingertips (8 12 16 20) to the palm centre divided by
  the palm width, mapped linearly from `closed_ratio` (fist, ~0.5) to `open_ratio` (spread hand, ~1.6). A
  heuristic, not a grip measurement.
- confidence = MediaPipe's handedness score.

Without calibration.json the back-end refuses, unless `default_fov_deg` is given: then K is the pinhole with
that horizontal field of view and the world frame is the camera frame (positions are then camera-relative only).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gfvla_conversion.common.episode import CameraCalibration
from gfvla_conversion.common.native_stderr import NativeStderrFilter
from gfvla_conversion.perception.base import Detections, PerceptionInput, detections_from_arrays
from gfvla_conversion.perception.geometry import median_depth, pose6, transform, undistort_pixel
from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import Entity

PALM = [0, 5, 9, 13, 17]
FINGERTIPS = [8, 12, 16, 20]
HANDS = ("left_hand", "right_hand")
BUNDLE_ENV = "GFVLA_HAND_LANDMARKER"


def default_bundle() -> Path:
    return Path(os.environ.get(BUNDLE_ENV) or Path(sys.prefix) / "share" / "gfvla" / "hand_landmarker.task")


def fov_calibration(width: int, height: int, fov_deg: float) -> CameraCalibration:
    f = (width / 2) / np.tan(np.radians(fov_deg) / 2)
    # Camera-relative positions by the user's choice (the default_fov_deg option): the world is the camera frame.
    return CameraCalibration(
        width,
        height,
        f,
        f,
        (width - 1) / 2,
        (height - 1) / 2,
        T_world_camera=np.eye(4),
        extrinsics="camera frame (default_fov_deg)",
    )


@dataclass
class MediaPipeHandsBackend:
    name: str = "mediapipe"
    camera: str | None = None  # which camera sees the hands; default the first
    model_path: str | None = (
        None  # hand_landmarker.task; default $GFVLA_HAND_LANDMARKER or .venv/share/gfvla/
    )
    mirrored: bool = False
    palm_width_m: float = 0.067
    closed_ratio: float = 0.5
    open_ratio: float = 1.6
    min_detection_confidence: float = 0.5
    default_fov_deg: float | None = None
    use_depth: bool = True
    depth_tolerance: float = (
        0.3  # depth farther than this fraction from the PnP range (an occluder) is ignored
    )

    def entities(self, source: Path) -> list[Entity]:
        return [Entity(h, "hand", "hand") for h in HANDS]

    @contextmanager
    def _landmarker(self, quiet: NativeStderrFilter) -> Iterator[Any]:
        """The HandLandmarker, created and closed with LiteRT's chatter kept off the console (see native_stderr)."""
        path = Path(self.model_path) if self.model_path else default_bundle()
        try:
            os.environ.setdefault("GLOG_minloglevel", "2")
            from mediapipe.tasks.python import BaseOptions
            from mediapipe.tasks.python.vision import HandLandmarker, HandLandmarkerOptions, RunningMode
        except ImportError:
            raise GfvlaError(
                "mediapipe back-end: MediaPipe is not installed; run scripts/setup_mediapipe.sh"
            ) from None
        if not path.is_file():
            raise GfvlaError(
                f"{path}: no hand landmarker bundle; run scripts/setup_mediapipe.sh "
                f"(or set {BUNDLE_ENV} / model_path to a hand_landmarker.task)"
            )
        opts = HandLandmarkerOptions(
            base_options=BaseOptions(model_asset_path=str(path)),
            running_mode=RunningMode.VIDEO,
            num_hands=2,
            min_hand_detection_confidence=self.min_detection_confidence,
        )
        try:
            with quiet.capturing():
                landmarker = HandLandmarker.create_from_options(opts)
        except Exception as exc:
            raise GfvlaError(
                f"{path}: MediaPipe cannot load it ({str(exc).splitlines()[0]}); "
                "delete it and rerun scripts/setup_mediapipe.sh"
            ) from None
        try:
            yield landmarker
        finally:
            with quiet.capturing():
                landmarker.close()

    def detect(self, inp: PerceptionInput) -> Detections:
        import mediapipe as mp

        cam = self.camera or next(iter(inp.cameras))
        if cam not in inp.cameras:
            raise GfvlaError(
                f"{inp.source}: no camera {cam!r} for the mediapipe back-end; cameras are {list(inp.cameras)}"
            )
        frames = inp.cameras[cam]
        calib = inp.calibration.get(cam)
        if calib is None:
            if self.default_fov_deg is None:
                raise GfvlaError(
                    f"{inp.source}/cameras/{cam}: no calibration.json; add it, or pass the mediapipe "
                    "option default_fov_deg to assume a pinhole camera (camera-relative positions)"
                )
            calib = fov_calibration(frames.width, frames.height, self.default_fov_deg)
        depth = inp.depth.get(cam) if self.use_depth else None
        n = inp.num_frames
        pos = np.full((n, 2, 3), np.nan)
        ori = np.full((n, 2, 3), np.nan)
        conf = np.zeros((n, 2))
        openness = {h: np.full(n, np.nan) for h in HANDS}
        depth_iter = iter(depth) if depth is not None else None
        with NativeStderrFilter() as quiet, self._landmarker(quiet) as lm:
            for i, rgb in enumerate(frames):
                if i >= n:
                    break
                d = next(depth_iter, None) if depth_iter is not None else None
                depth_m = d.astype(np.float64) * calib.depth_scale_m if d is not None else None
                image = mp.Image(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(rgb))
                with quiet.capturing():  # LiteRT's chatter, on the first inference and on others
                    res = lm.detect_for_video(image, int(round(i * 1000.0 / inp.fps)))
                for lms, wlms, hd in zip(res.hand_landmarks, res.hand_world_landmarks, res.handedness):
                    label, score = hd[0].category_name.lower(), float(hd[0].score)
                    if self.mirrored:
                        label = {"left": "right", "right": "left"}.get(label, label)
                    k = HANDS.index(f"{label}_hand") if f"{label}_hand" in HANDS else None
                    if k is None or score <= conf[i, k]:
                        continue
                    px = np.array([[p.x * rgb.shape[1], p.y * rgb.shape[0]] for p in lms])
                    world = np.array([[p.x, p.y, p.z] for p in wlms])
                    est = self.hand_pose(px, world, calib, depth_m)
                    if est is None:
                        continue
                    pos[i, k], ori[i, k] = pose6(calib.world_from_camera(f"{inp.source}/cameras/{cam}") @ est)
                    conf[i, k] = score
                    openness[HANDS[k]][i] = self.openness(world)
        ents = [Entity(h, "hand", "hand") for h in HANDS]
        notes = {
            "perception": self.name,
            "mediapipe": {
                "camera": cam,
                "palm_width_m": self.palm_width_m,
                "mirrored": self.mirrored,
                "calibrated": cam in inp.calibration,
                "depth": depth is not None,
            },
        }
        return detections_from_arrays(ents, inp.fps, pos, ori, conf, str(inp.source), openness, notes)

    def hand_pose(
        self, px: np.ndarray, world: np.ndarray, calib: CameraCalibration, depth_m: np.ndarray | None
    ) -> np.ndarray | None:
        """T_camera_hand from 21 image landmarks (pixels) and world landmarks (hand-centred metres)."""
        import cv2

        width = np.linalg.norm(world[5] - world[17])
        if not width > 1e-6:
            return None
        world = world * (self.palm_width_m / width)
        K, dist = calib.K, np.asarray(calib.distortion, dtype=np.float64)
        ok, rvec, tvec = cv2.solvePnP(world, px, K, dist, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            return None
        R = cv2.Rodrigues(rvec)[0]
        t = tvec.reshape(3)
        palm = world[PALM].mean(axis=0)
        y = world[9] - world[0]
        y /= np.linalg.norm(y)
        x = world[5] - world[17]
        x -= (x @ y) * y
        x /= np.linalg.norm(x)
        frame = np.stack([x, y, np.cross(x, y)], axis=1)
        centre = R @ palm + t
        if centre[2] <= 0:
            return None
        if depth_m is not None:
            uv = px[PALM].mean(axis=0)
            z = median_depth(depth_m, uv[0], uv[1], radius=max(1, int(np.ptp(px[PALM, 0]) / 6)))
            if np.isfinite(z) and abs(z - centre[2]) <= self.depth_tolerance * centre[2]:
                centre = undistort_pixel(uv[0], uv[1], K, dist) * z
        return transform(R @ frame, centre)

    def openness(self, world: np.ndarray) -> float:
        palm = world[PALM].mean(axis=0)
        width = np.linalg.norm(world[5] - world[17])
        ratio = np.mean(np.linalg.norm(world[FINGERTIPS] - palm, axis=1)) / max(width, 1e-6)
        return float(np.clip((ratio - self.closed_ratio) / (self.open_ratio - self.closed_ratio), 0.0, 1.0))
