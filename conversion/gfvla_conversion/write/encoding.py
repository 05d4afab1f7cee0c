"""How a conversion encodes its videos: LeRobot's streaming encoder, and the presets chosen for the job.

* **Streaming** (`LeRobotDataset.create(streaming_encoding=True)`): one encoder thread per camera encodes frames
  as they arrive, so no temporary PNG is written and read back per frame, and encoding overlaps reading, perception
  and the gf columns (PyAV releases the GIL while it encodes). LeRobot built it for live recording, where a frame
  that finds the encoder's queue full is dropped; a conversion must never drop a frame, so the writer waits until
  every queue has room before each frame and refuses an episode that lost one
  (`gfvla_conversion.lerobot_changes.streaming_encoder`, which reads LeRobot's private attributes for it).
  The encoder threads hand RGB frames to PyAV as the array's own bytes instead of through PIL (`rgb_handover`).
* **Presets.** RGB: h264 `ultrafast` (as before). Depth: LeRobot's 12-bit HEVC (x265) with `lossless=1`, whose
  output is bit-exact at every preset: the preset trades only speed for file size. `ultrafast` is the default here
  (several times faster than x265's default `medium`; files somewhat larger: `benchmarks/bench_conversion.py`
  prints both). Its largest coding unit is 16 px instead of the preset's 32 (`depth_ctu`): LeRobot keeps a
  keyframe every second frame (`g=2`, for random access while training), so half the depth frames are lossless
  intra frames, and on those x265 spends most of its time choosing between 32 and 16 px units. Measured on the
  simulated 640x480 depth streams (one thread): 11.6 -> 7.6 ms per frame, files 8 % larger, the decoded frames
  bit-exact either way; in a whole demo conversion x265 was a third of the CPU before. Its mode decision runs at
  rate-distortion level 1 instead of the preset's 2 (`depth_rd`): on the same streams 8.2-9.0 -> 7.8-8.1 ms of CPU
  per frame (x265's threads included, medians of 3, three runs), files 0.7 % larger, the frames bit-exact.
* **Depth keyframes** (`depth_gop`, `--depth-gop`): LeRobot's interval (2) by default. A longer one makes the
  depth videos cheaper to encode and smaller (`benchmarks/bench_conversion.py --only demos`: at 10 the command
  took 7-10 % less CPU and wrote half the depth bytes), and reading a random frame in training slower: the decoder
  starts at the keyframe before it, so up to `gop - 1` frames more are decoded per random access. The frames stay
  bit-exact.

Streaming is the default for trials too (two 240x320 JPEG cameras), chosen by measurement
(`benchmarks/bench_conversion.py --only encoding`): in process, 4 trial bags x 8 s (956 frames), medians of 3
back-to-back pairs, streaming 6.0 s wall / 8.4 s process CPU, LeRobot's batch encoding 8.2 s /
8.2 s (temporary PNGs written and read back, on the converting thread): 1.37x faster for the same CPU. Before
`image_stats` (LeRobot's per-frame image statistics in one compiled pass, the same numbers) streaming cost 12
% more CPU than batch: its encoder threads spent 3.1 ms per frame per camera on those statistics, holding the
interpreter lock. The two modes do not write the same dataset: the frames, videos and rows are identical, the
image statistics in `meta/stats.json` are not (all frames against a sample of 100 per episode); a kind's
datasets must not depend on such a setting, so there is one default. `streaming=False` remains for measurement.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from gfvla_data.errors import GfvlaError

X265_PRESETS = (
    "ultrafast",
    "superfast",
    "veryfast",
    "faster",
    "fast",
    "medium",
    "slow",
    "slower",
    "veryslow",
    "placebo",
)
DEFAULT_DEPTH_PRESET = "ultrafast"
DEPTH_CTU_SIZES = (16, 32, 64)  # x265's --ctu
DEFAULT_DEPTH_CTU = 16
DEPTH_RD_LEVELS = (1, 2, 3, 4, 5, 6)  # x265's --rd
DEFAULT_DEPTH_RD = 1


@dataclass(frozen=True)
class EncodingOptions:
    streaming: bool = True  # encode while frames arrive (no temporary PNGs)
    depth_preset: str = DEFAULT_DEPTH_PRESET  # x265 preset of the lossless depth streams
    depth_ctu: int | None = DEFAULT_DEPTH_CTU  # x265's largest coding unit (px); None: the preset's own
    depth_rd: int | None = (
        DEFAULT_DEPTH_RD  # x265's mode-decision (rate-distortion) level; None: the preset's
    )
    depth_gop: int | None = None  # keyframe interval of the depth videos; None: LeRobot's (2)
    queue_frames: int = 30  # frames buffered per camera before the writer waits

    def __post_init__(self) -> None:
        if self.depth_preset not in X265_PRESETS:
            raise GfvlaError(f"--depth-preset {self.depth_preset}: use one of {', '.join(X265_PRESETS)}")
        if self.depth_ctu is not None and self.depth_ctu not in DEPTH_CTU_SIZES:
            raise GfvlaError(
                f"--depth-ctu {self.depth_ctu}: use one of {', '.join(map(str, DEPTH_CTU_SIZES))} or preset"
            )
        if self.depth_rd is not None and self.depth_rd not in DEPTH_RD_LEVELS:
            raise GfvlaError(
                f"--depth-rd {self.depth_rd}: use one of {', '.join(map(str, DEPTH_RD_LEVELS))} or preset"
            )
        if self.depth_gop is not None and (
            isinstance(self.depth_gop, bool) or not isinstance(self.depth_gop, int) or self.depth_gop < 1
        ):
            raise GfvlaError(
                f"--depth-gop {self.depth_gop}: use a whole number of frames >= 1 (1: every frame a "
                "keyframe; LeRobot's default is 2)"
            )

    def to_dict(self) -> dict:
        return {
            "streaming": self.streaming,
            "depth_preset": self.depth_preset,
            "depth_ctu": self.depth_ctu,
            "depth_rd": self.depth_rd,
            "depth_gop": self.depth_gop,
            "queue_frames": self.queue_frames,
        }

    @classmethod
    def from_dict(cls, d: dict | None) -> EncodingOptions:
        return cls(**(d or {}))


def rgb_encoder(vcodec: str) -> Any:
    from lerobot.configs.video import RGBEncoderConfig

    return (
        RGBEncoderConfig(vcodec=vcodec, preset="ultrafast")
        if vcodec in ("h264", "hevc")
        else RGBEncoderConfig(vcodec=vcodec)
    )


def native_log_level() -> str:
    """The console level the command asked of the libraries' own output (`GFVLA_NATIVE_LOG_LEVEL`, set by
    `gfvla`: `error` by default, `info` with --verbose); `info`, their own default, when unset (gfvla used as
    a library)."""
    return os.environ.get("GFVLA_NATIVE_LOG_LEVEL", "info")


def depth_encoder(
    preset: str = DEFAULT_DEPTH_PRESET,
    ctu: int | None = DEFAULT_DEPTH_CTU,
    gop: int | None = None,
    rd: int | None = DEFAULT_DEPTH_RD,
) -> Any:
    """LeRobot's lossless 12-bit HEVC depth encoder at `preset` with coding units of at most `ctu` px and
    x265's mode decision at level `rd` (None: the preset's, for either), a keyframe every `gop` frames (None:
    LeRobot's default), with x265's own console output at the level the command asked for
    (`GFVLA_NATIVE_LOG_LEVEL`, set by `gfvla`; x265's default, info, when unset)."""
    from lerobot.configs.video import DepthEncoderConfig

    level = native_log_level()
    if level == "error":
        import av.logging

        av.logging.set_libav_level(
            av.logging.ERROR
        )  # FFmpeg's own printing, once LeRobot restores it after an encode
    params = (
        f"lossless=1:log-level={level}"
        + (f":ctu={ctu}" if ctu is not None else "")
        + (f":rd={rd}" if rd is not None else "")
    )
    keyframes = {} if gop is None else {"g": gop}
    return DepthEncoderConfig(preset=preset, extra_options={"x265-params": params}, **keyframes)
