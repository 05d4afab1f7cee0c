"""Camera streams of one episode, from the dataset's MP4 chunks (PyAV; torchcodec does not load here).

rerun decodes H.264 and AV1 itself, so for those the episode's span of the MP4 is copied packet by packet into
a small MP4 of its own (no re-encoding) and logged as an `rr.AssetVideo`. Other codecs (HEVC, and every depth
stream: LeRobot stores depth as 12-bit HEVC) are decoded here, frame by frame.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator

import numpy as np

from gfvla_data.errors import GfvlaError
from gfvla_viewer.reader import VideoSpan

# Codecs the rerun viewer decodes from an AssetVideo (native and web).
ASSET_CODECS = ("h264", "av1", "libsvtav1", "libaom-av1", "libdav1d")


def is_asset_codec(span: VideoSpan) -> bool:
    return not span.is_depth and span.codec.lower() in ASSET_CODECS


def episode_mp4(span: VideoSpan) -> bytes:
    """The episode's packets [from_s, to_s) remuxed into a stand-alone MP4 whose time starts at 0.

    LeRobot encodes every episode on its own before concatenating, so the span starts on a key frame."""
    import av

    buf = io.BytesIO()
    try:
        with av.open(str(span.path)) as src, av.open(buf, "w", format="mp4") as dst:
            stream = src.streams.video[0]
            # opaque: a remux needs no codec; AV1's decoder name (libdav1d) is no encoder the muxer could look up
            out = dst.add_stream_from_template(stream, opaque=True)
            tb = stream.time_base
            start, end = round(span.from_s / tb), round(span.to_s / tb)
            half = max(1, round(0.5 / (float(stream.average_rate or 30) * tb)))  # half a frame, in ticks
            src.seek(start, stream=stream, backward=True, any_frame=False)
            count = 0
            for packet in src.demux(stream):
                if packet.pts is None or packet.size == 0 or packet.pts < start - half:
                    continue
                if packet.pts >= end - half:
                    break
                packet.pts -= start
                packet.dts -= start
                packet.stream = out
                dst.mux(packet)
                count += 1
    except av.FFmpegError as exc:
        raise GfvlaError(
            f"{span.path}: cannot read video ({exc}); the file is damaged, convert the dataset again"
        ) from None
    if count == 0:
        raise GfvlaError(
            f"{span.path}: no frames in [{span.from_s}, {span.to_s}) s for {span.key}; "
            "meta/episodes does not match the video, repair the dataset"
        )
    return buf.getvalue()


def decode_frames(span: VideoSpan) -> Iterator[np.ndarray]:
    """The episode's frames one at a time: HxWx3 uint8 RGB, or HxW uint16 millimetres for depth."""
    import av

    depth_args = _depth_args(span) if span.is_depth else None
    try:
        with av.open(str(span.path)) as src:
            stream = src.streams.video[0]
            tb = stream.time_base
            half = 0.5 / float(stream.average_rate or 30)
            src.seek(round(span.from_s / tb), stream=stream, backward=True, any_frame=False)
            for frame in src.decode(stream):
                if frame.pts is None:
                    continue
                t = float(frame.pts * tb)
                if t < span.from_s - half:
                    continue
                if t >= span.to_s - half:
                    break
                if depth_args is None:
                    yield frame.to_ndarray(format="rgb24")
                else:
                    yield _dequantize(frame.to_ndarray(format="gray12le"), depth_args)
    except av.FFmpegError as exc:
        raise GfvlaError(
            f"{span.path}: cannot decode video ({exc}); the file is damaged, convert the dataset again"
        ) from None


# LeRobot's 12-bit depth quantizer (lerobot.datasets.depth_utils), inverted here in NumPy so that viewing
# needs no torch; the defaults are lerobot.configs.video's, and tests compare against lerobot's own dequantize_depth.
DEPTH_QMAX = 4095
DEPTH_DEFAULTS = {"depth_min": 0.01, "depth_max": 10.0, "shift": 3.5, "use_log": True}


def depth_floor_mm(span: VideoSpan) -> int:
    """The smallest depth the quantizer gives back (its depth_min): what a pixel without a reading decodes to."""
    return int(round(float(_depth_args(span)["depth_min"]) * 1000.0))


def _depth_args(span: VideoSpan) -> dict:
    return {
        k: span.info.get(f"video.{k}", v) if span.info.get(f"video.{k}") is not None else v
        for k, v in DEPTH_DEFAULTS.items()
    }


def _dequantize(codes: np.ndarray, args: dict) -> np.ndarray:
    """12-bit codes -> uint16 millimetres, with LeRobot's exact float32 operation order."""
    lo, hi, shift = float(args["depth_min"]), float(args["depth_max"]), float(args["shift"])
    if args["use_log"]:
        log_lo, log_hi = math.log(lo + shift), math.log(hi + shift)
        scale, offset = (log_hi - log_lo) / DEPTH_QMAX, log_lo
    else:
        scale, offset = (hi - lo) / DEPTH_QMAX, lo
    buf = np.empty(codes.shape, dtype=np.float32)
    np.multiply(codes, scale, out=buf)
    np.add(buf, offset, out=buf)
    if args["use_log"]:
        np.exp(buf, out=buf)
        np.subtract(buf, shift, out=buf)
    np.clip(buf, lo, hi, out=buf)
    np.multiply(buf, 1000.0, out=buf)
    np.rint(buf, out=buf)
    return np.clip(buf, 0, 65535).astype(np.uint16)
