"""Hand-made episodes for the dataset tests: one hand carries a red cube next to a blue cube.

Tiny on purpose (48x64 images, 40 frames at 10 fps, h264) so that writing a dataset takes about a second.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from gfvla_conversion.episode import DUAL_ARM_NAMES, CameraCalibration, SourceEpisode
from gfvla_conversion.schema import CameraSpec, DatasetSpec, Roster, RosterEntity
from gfvla_data.config import EngineConfig
from gfvla_data.tracks import Entity, Tracks, make_tracks

FPS = 10
H, W = 48, 64
# Top camera 0.8 m above the table looking straight down (OpenCV camera frame: x right, y down, z forward).
TOP_CAMERA_POSE = np.array([[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, -1.0, 0.8], [0, 0, 0, 1]])
T = 40
ROSTER = Roster(
    hands=(RosterEntity("left_hand", "hand", "hand"), RosterEntity("right_hand", "hand", "hand")),
    objects=(RosterEntity("red_cube", "object", "cube"), RosterEntity("blue_cube", "object", "cube")),
)
CONFIG = EngineConfig(window_s=0.5, trend_samples=4)


def spec(depth: bool = False) -> DatasetSpec:
    return DatasetSpec(roster=ROSTER, fps=FPS, cameras=(CameraSpec("top", H, W, depth=depth),), vcodec="h264")


def carry_tracks(shift: float = 0.0) -> Tracks:
    """left_hand reaches the red cube (frames 0-9), carries it to the blue cube (10-29), leaves (30-39).
    The right hand is not in this episode (the roster pads it)."""
    t = np.arange(T)
    red0 = np.array([0.30 + shift, 0.0, 0.025])
    blue = np.array([0.60 + shift, 0.10, 0.025])
    red_end = blue + np.array([-0.06, 0.0, 0.0])
    s_carry = np.clip((t - 10) / 19, 0, 1)
    red = red0 + s_carry[:, None] * (red_end - red0)
    hand = red + np.array([0.0, 0.0, 0.035])
    reach = np.clip(t / 9, 0, 1)[:, None]
    start = np.array([0.10 + shift, -0.20, 0.20])
    hand = np.where(t[:, None] < 10, start + reach * (hand[10] - start), hand)
    leave = np.clip((t - 30) / 9, 0, 1)[:, None]
    hand = np.where(t[:, None] >= 30, hand[30] + leave * np.array([-0.2, -0.2, 0.2]), hand)
    rng = np.random.default_rng(1)
    hand = hand + rng.normal(0, 0.002, hand.shape)  # jitter: the entropy needs symbols to count
    pos = np.stack([hand, red, np.repeat(blue[None], T, 0)], axis=1)
    ents = [Entity("left_hand", "hand", "hand"), Entity("red_cube", "object", "cube"),
            Entity("blue_cube", "object", "cube")]
    return make_tracks(ents, pos, FPS, source="carry.parquet")


class Frames:
    """A FrameSource of random images (uint8 HxWx3, or uint16 HxW for depth)."""

    def __init__(self, n: int, seed: int, depth: bool = False):
        self.n, self.seed, self.depth = n, seed, depth
        self.height, self.width = H, W

    def __len__(self) -> int:
        return self.n

    def __iter__(self):
        rng = np.random.default_rng(self.seed)
        for _ in range(self.n):
            if self.depth:
                yield rng.integers(300, 1500, (H, W), dtype=np.uint16)
            else:
                yield rng.integers(0, 256, (H, W, 3), dtype=np.uint8)


def make_episode(seed: int = 0, depth: bool = False, instruction: str = "put the red cube by the blue cube") -> SourceEpisode:
    tracks = carry_tracks(shift=0.01 * seed)
    state = np.zeros((T, len(DUAL_ARM_NAMES)), np.float32)
    state[:, :3] = tracks.position[:, 0]
    state[:, 6] = 1.0
    state[:, 13] = 1.0
    action = np.roll(state, -1, axis=0)
    action[-1] = state[-1]
    src = Path(f"/data/demo_{seed}.mp4")
    return SourceEpisode(
        source=src, source_sha256=hashlib.sha256(str(src).encode()).hexdigest(), kind="demo", fps=FPS,
        timestamps=np.arange(T) / FPS, instruction=instruction, tracks=tracks, state=state, action=action,
        cameras={"top": Frames(T, seed)}, depth={"top": Frames(T, seed, depth=True)} if depth else {},
        calibration={"top": CameraCalibration(width=W, height=H, fx=60.0, fy=60.0, cx=W / 2, cy=H / 2,
                                              T_world_camera=TOP_CAMERA_POSE)},
        perception="tracks", metadata={"success": True, "seed": seed},
    )


def analyze(tracks: Tracks, instruction: str = "put the red cube by the blue cube"):
    from gfvla_data.pipeline import analyze as pipeline_analyze

    return pipeline_analyze(tracks, CONFIG, instruction)
