"""Send one episode to a rerun recording: the columns of `columns.episode_series`, the cameras, the blueprint.

Cameras: H.264 / AV1 videos go in as the episode's own MP4 (`rr.AssetVideo`) plus one `rr.VideoFrameReference`
per frame (columnar, no decoding); other codecs and depth are decoded with PyAV and sent as `rr.EncodedImage`
(JPEG) or `rr.EncodedDepthImage` (16-bit PNG, millimetres); `image` features are sent as the PNG bytes stored
in the parquet.
"""

from __future__ import annotations

import json

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from tqdm import tqdm

from gfvla_data.errors import GfvlaError
from gfvla_viewer.blueprint import build_blueprint
from gfvla_viewer.columns import LEGEND_MAX_SERIES, Series, episode_series
from gfvla_viewer.reader import Episode
from gfvla_viewer.video import decode_frames, depth_floor_mm, episode_mp4, is_asset_codec

IMAGE_PREFIX = "observation.images."
JPEG_QUALITY = 90
DEPTH_COLORMAP = "turbo"
DEPTH_PNG_LEVEL = (
    1  # zlib level: the fastest; higher levels shrink depth PNGs little and cost several times more
)
DEPTH_SAMPLE_EVERY = 10  # frames between the samples that set a depth stream's colour range
DEPTH_PERCENTILES = (1.0, 99.0)  # of the sampled valid pixels: the scene's depth span, robust to stray pixels
EYE_DIRECTION = np.array(
    [0.0, -0.78, 0.62]
)  # the 3D view looks at the scene from the demonstrator's side, above
EYE_MIN_DISTANCE_M = 0.6


def recording_id(dataset_name: str, index: int) -> str:
    return f"{dataset_name}_episode_{index}"


def camera_path(key: str) -> str:
    return "cameras/" + (key[len(IMAGE_PREFIX) :] if key.startswith(IMAGE_PREFIX) else key)


def time_columns(ep: Episode, rows: np.ndarray) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn("frame_index", sequence=ep.frame_index[rows]),
        rr.TimeColumn("timestamp", duration=ep.timestamp[rows]),
    ]


def send_series(rec: rr.RecordingStream, ep: Episode, series: list[Series]) -> None:
    for s in series:
        for st in s.static:
            rec.log(s.path, st, static=True)
        if len(s.rows):
            rec.send_columns(s.path, indexes=time_columns(ep, s.rows), columns=s.columns())


def _set_frame(rec: rr.RecordingStream, ep: Episode, i: int) -> None:
    rec.set_time("frame_index", sequence=int(ep.frame_index[i]))
    rec.set_time("timestamp", duration=float(ep.timestamp[i]))


def log_cameras(rec: rr.RecordingStream, ep: Episode, progress: bool = True) -> list[str]:
    paths = []
    for key, span in ep.videos.items():
        path = camera_path(key)
        paths.append(path)
        if is_asset_codec(span):
            asset = rr.AssetVideo(contents=episode_mp4(span), media_type="video/mp4")
            rec.log(path, asset, static=True)
            nanos = asset.read_frame_timestamps_nanos()[: ep.num_frames]
            rows = np.arange(len(nanos))
            rec.send_columns(
                path, indexes=time_columns(ep, rows), columns=rr.VideoFrameReference.columns_nanos(nanos)
            )
            continue
        frames = tqdm(
            decode_frames(span),
            total=ep.num_frames,
            desc=f"decode {key}",
            leave=False,
            disable=not progress,
            unit="frame",
        )
        samples = []
        floor = depth_floor_mm(span) if span.is_depth else 0
        for i, frame in enumerate(frames):
            if i >= ep.num_frames:
                break
            _set_frame(rec, ep, i)
            if span.is_depth:
                # LeRobot's quantizer returns "no reading" (0) as its depth_min; rerun shows 0 as no depth.
                frame[frame <= floor] = 0
                rec.log(path, encoded_depth(frame))
                if i % DEPTH_SAMPLE_EVERY == 0:
                    sub = frame[::4, ::4]
                    samples.append(sub[sub > 0])
            else:
                rec.log(path, rr.Image(frame).compress(jpeg_quality=JPEG_QUALITY))
        if samples:
            rec.log(path, depth_style(np.concatenate(samples)), static=True)
    for key in ep.image_keys:
        path = camera_path(key)
        paths.append(path)
        for i, png in enumerate(ep.iter_images(key)):
            _set_frame(rec, ep, i)
            rec.log(path, rr.EncodedImage(contents=png, media_type="image/png"))
    rec.reset_time()
    return paths


def encoded_depth(frame_mm: np.ndarray) -> rr.EncodedDepthImage:
    """A depth frame as a lossless 16-bit PNG: a viewer keeps the encoded frames and decodes only the one on
    screen, where raw frames (600 kB each at 640x480) fill a web viewer's memory before an episode has loaded."""
    import cv2

    ok, png = cv2.imencode(".png", frame_mm, [cv2.IMWRITE_PNG_COMPRESSION, DEPTH_PNG_LEVEL])
    if not ok:
        raise GfvlaError(f"cannot encode a {frame_mm.shape} {frame_mm.dtype} depth frame as PNG")
    return rr.EncodedDepthImage(blob=png.tobytes(), media_type="image/png", meter=1000.0)


def depth_style(valid_mm: np.ndarray) -> rr.EncodedDepthImage:
    """The colour map of a depth stream over its own span (the table and what is on it), not 0..max."""
    if valid_mm.size == 0:
        return rr.EncodedDepthImage.from_fields(colormap=DEPTH_COLORMAP)
    lo, hi = np.percentile(valid_mm, DEPTH_PERCENTILES)
    return rr.EncodedDepthImage.from_fields(
        colormap=DEPTH_COLORMAP, depth_range=[float(lo), float(max(hi, lo + 1.0))]
    )


def log_frusta(rec: rr.RecordingStream, ep: Episode) -> None:
    """Camera frusta in the world, where the provenance carries calibrations ({cam: fx fy cx cy width height
    T_world_camera}); converters that do not record them give no frusta. An identity pose is the converters'
    "no extrinsics given" default (a camera in the table's origin), so it draws no frustum either."""
    if "gf.provenance" not in ep.strings:
        return
    prov = json.loads(ep.strings["gf.provenance"][0])
    calib = prov.get("calibration") or (prov.get("metadata") or {}).get("calibration") or {}
    for cam, c in calib.items():
        try:
            k = [[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1]]
            t = np.asarray(c.get("T_world_camera", np.eye(4)), dtype=np.float64).reshape(4, 4)
            res = [c["width"], c["height"]]
        except (KeyError, TypeError, ValueError):
            continue  # a calibration the viewer cannot read: no frustum rather than no recording
        if np.allclose(t, np.eye(4)):
            continue
        path = f"world/cameras/{cam}"
        rec.log(path, rr.Transform3D(translation=t[:3, 3], mat3x3=t[:3, :3]), static=True)
        rec.log(
            path,
            rr.Pinhole(
                image_from_camera=k,
                resolution=res,
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.1,
            ),
            static=True,
        )


def log_episode(rec: rr.RecordingStream, ep: Episode, progress: bool = True) -> list[Series]:
    rec.send_recording_name(f"{ep.meta.name} episode {ep.index}")
    series = episode_series(ep)
    # The blueprint goes first: a viewer that is streamed into (or loads a large file) would otherwise lay the
    # views out on its own until the end arrives.
    cameras = camera_paths(ep)
    rec.send_blueprint(build_blueprint({s.path for s in series}, cameras, legends(series), world_eye(series)))
    send_series(rec, ep, series)
    log_frusta(rec, ep)
    log_cameras(rec, ep, progress)
    return series


def camera_paths(ep: Episode) -> list[str]:
    """The entity paths `log_cameras` logs, in its order."""
    return [camera_path(k) for k in ep.videos] + [camera_path(k) for k in ep.image_keys]


def legends(series: list[Series]) -> dict[str, bool]:
    """A legend only where it can list every series without covering the plot."""
    return {
        s.path: s.fields["scalars"].shape[1] <= LEGEND_MAX_SERIES for s in series if s.archetype is rr.Scalars
    }


def world_eye(series: list[Series]) -> rrb.EyeControls3D | None:
    """Frame the hands and objects (not the camera frusta, which would make them tiny): look at their centre
    from the demonstrator's side, from far enough to see where all of them go during the episode."""
    centers = [
        s.fields["centers"]
        for s in series
        if s.path.startswith(("world/objects/", "world/hands/"))
        and "centers" in s.fields
        and not s.path.endswith("/label")
    ]
    points = np.concatenate([c for c in centers if len(c)]) if any(len(c) for c in centers) else None
    if points is None:
        return None
    target = points.mean(axis=0)
    extent = float(np.max(np.ptp(points[:, :2], axis=0)))
    distance = max(EYE_MIN_DISTANCE_M, 1.3 * extent)
    return rrb.EyeControls3D(
        kind="Orbital", position=target + distance * EYE_DIRECTION, look_target=target, eye_up=[0.0, 0.0, 1.0]
    )


def new_recording(dataset_name: str, index: int) -> rr.RecordingStream:
    """One recording per episode, all of a dataset under one application (the viewer lists them together)."""
    return rr.RecordingStream(
        application_id=f"gfvla {dataset_name}", recording_id=recording_id(dataset_name, index)
    )
