"""The converters' common intermediate: one source recording, aligned onto a constant-fps grid.

Readers (`trials` for ROS 2 bags, `demos` for demonstration folders with a perception back-end) produce a
`SourceEpisode`; the dataset writer enriches it with the engine (features, graphs, segments, plan) and writes
it through `LeRobotDataset.add_frame`. Images stay lazy (`FrameSource`): an episode is held decoded in RAM
only where a reader keeps its frames for the writer within a fixed budget (`demo_frames.KeptFrames`).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import Tracks

# 14-D dual-arm layout shared by state and action: per arm x y z roll pitch yaw gripper, left first, 1 = open.
ARM_FIELDS = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")
DUAL_ARM_NAMES = [f"{arm}_{f}" for arm in ("left", "right") for f in ARM_FIELDS]


class FrameSource(Protocol):
    """A camera stream on the episode's frame grid: frame i as an HWC uint8 RGB array."""

    height: int
    width: int

    def __len__(self) -> int: ...

    def __iter__(self) -> Iterator[np.ndarray]: ...


@dataclass
class CameraCalibration:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    # Camera pose in the world (OpenCV camera frame); None = unknown (stored as null, never guessed as identity).
    T_world_camera: np.ndarray | None = None
    depth_scale_m: float = 0.001
    extrinsics: str = (
        "given"  # where T_world_camera came from: calibration.json, topic map, /tf_static, unknown
    )

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=np.float64)

    def world_from_camera(self, where: str) -> np.ndarray:
        """T_world_camera, or a one-line error naming `where` when the extrinsics are unknown."""
        if self.T_world_camera is None:
            raise GfvlaError(
                f"{where}: the camera's pose in the world (T_world_camera) is unknown; add it to the "
                "calibration (calibration.json, the topic map's T_world_camera or /tf_static)"
            )
        return self.T_world_camera


@dataclass
class StreamAlignment:
    """How one source stream was put on the grid: its estimated offset and the worst |dt| to the sample used."""

    topic: str
    method: str  # "nearest" | "linear" | "slerp"
    offset_s: float
    worst_dt_s: float
    samples: int


@dataclass
class SourceEpisode:
    source: Path
    source_sha256: str
    kind: str  # "demo" | "trial"
    fps: float
    timestamps: np.ndarray  # (T,) seconds from the episode start, = frame_index / fps
    instruction: str
    tracks: Tracks  # hands (or end effectors playing hands) and objects, on the same grid
    state: np.ndarray  # (T, 14) float32, DUAL_ARM_NAMES
    action: np.ndarray  # (T, 14) float32, DUAL_ARM_NAMES
    cameras: dict[str, FrameSource] = field(default_factory=dict)
    depth: dict[str, FrameSource] = field(default_factory=dict)  # HxW uint16 millimetres
    calibration: dict[str, CameraCalibration] = field(default_factory=dict)
    perception: str = (
        ""  # back-end name for demos ("aruco", "mediapipe+aruco", "tracks", ...); "poses" for trials
    )
    alignment: list[StreamAlignment] = field(default_factory=list)
    detection_rate: dict[str, float] = field(default_factory=dict)  # per entity, fraction of frames detected
    metadata: dict = field(default_factory=dict)  # success, events, task, seed ... as recorded
    # When the dataset's rate is below the source rate (`gfvla_conversion.readers.timebase`): `tracks` stay on
    # the source grid so the engine's windows keep their samples, and frame k of the dataset is tracks frame
    # analysis_frames[k]. None: `tracks` are on the dataset's grid.
    analysis_frames: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return int(self.timestamps.shape[0])
