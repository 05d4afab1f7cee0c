"""The one H.264 MP4 writer of gfvla's recordings (raw camera streams of demo folders and rollouts, not the
videos of a LeRobot dataset, which LeRobot's own encoders write). PyAV is imported when a writer opens, so
that importing this module loads no FFmpeg library."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np


class H264Writer:
    """Constant-rate H.264 (yuv420p) MP4 through PyAV's bundled FFmpeg, one RGB frame at a time."""

    def __init__(
        self, path: str | Path, width: int, height: int, fps: float, crf: int = 18, preset: str = "superfast"
    ):  # superfast: ~2 ms/frame at 640x480 (veryfast: ~3)
        import av  # lazily: see the module's docstring

        self._av = av
        self.container = av.open(str(path), "w")
        self.stream = self.container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1000))
        self.stream.width, self.stream.height, self.stream.pix_fmt = width, height, "yuv420p"
        self.stream.options = {"preset": preset, "crf": str(crf)}
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        frame = self._av.VideoFrame.from_ndarray(rgb, format="rgb24")
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()
