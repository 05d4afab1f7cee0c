"""Human demonstration folder (docs/raw_formats.md) -> `SourceEpisode` (kind "demo").

    episode = read_demo("demo_000000", backend="aruco")            # or "mediapipe", "mediapipe+aruco", "tracks", ...

Cameras and depth stay lazy `FrameSource`s; the frames perception decodes are kept for the writer within a memory
budget (`demo_frames.KeptFrames`), so each is decoded once. The perception back-end turns the cameras into tracks
of hands and objects (`gfvla_conversion.perception`); undetected frames stay masked and are counted in
`detection_rate`.
`state`/`action` follow `demo_state` (hands in the 14-D dual-arm layout, action = next state). `ground_truth/`
is never read here.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gfvla_conversion.common.episode import CameraCalibration, FrameSource, SourceEpisode
from gfvla_conversion.perception import Backend, PerceptionInput, create_backend
from gfvla_conversion.perception.markers import MarkerMap, read_markers
from gfvla_conversion.readers.demo_frames import DepthFrames, ImageFolderFrames, KeptFrames, VideoFrames
from gfvla_conversion.readers.demo_state import UNKNOWN_GRIPPER, demo_hand_state
from gfvla_data.errors import GfvlaError
from gfvla_data.fileio import read_document

DEMO_FORMAT = "gfvla.demo/1"


def read_demo(
    folder: str | Path,
    backend: str | Backend = "aruco",
    *,
    backend_options: dict[str, dict] | None = None,
    cameras: list[str] | None = None,
    unknown_gripper: float = UNKNOWN_GRIPPER,
    wait_while_decoding: Callable[[], None] | None = None,
) -> SourceEpisode:
    """Read one demonstration folder and run perception on it. `cameras` restricts which cameras are used.

    With `wait_while_decoding`, the camera streams start decoding in background threads as soon as they are
    opened (`KeptFrames.start_keeping`) and it is called then, before anything else is read:
    `sources.read_source` waits there for torch's import, which leaves a core idle. Otherwise perception
    decodes the frames as it reads them."""
    folder = Path(folder)
    meta = read_meta(folder)
    fps, n = float(meta["fps"]), int(meta["num_frames"])
    names = cameras or list(
        meta.get("cameras") or sorted(p.name for p in (folder / "cameras").glob("*") if p.is_dir())
    )
    if not names:
        raise GfvlaError(f"{folder}: no cameras/<cam>/ folder; a demo needs at least one RGB camera")
    rgb: dict[str, FrameSource] = {}
    depth: dict[str, FrameSource] = {}
    for cam in names:
        cdir = folder / "cameras" / cam
        rgb[cam] = open_rgb(cdir, n)
        if (cdir / "depth").is_dir():
            depth[cam] = DepthFrames.open(cdir / "depth", n)
            if (depth[cam].height, depth[cam].width) != (rgb[cam].height, rgb[cam].width):
                raise GfvlaError(
                    f"{cdir / 'depth'}: depth is {depth[cam].width}x{depth[cam].height} but RGB is "
                    f"{rgb[cam].width}x{rgb[cam].height}; depth must be registered to the RGB camera"
                )
    rgb = {cam: KeptFrames(src, src.height * src.width * 3) for cam, src in rgb.items()}
    depth = {cam: KeptFrames(src, src.height * src.width * 2) for cam, src in depth.items()}
    streams = [*rgb.values(), *depth.values()]
    try:
        if wait_while_decoding is not None:
            for stream in streams:
                stream.start_keeping()
            wait_while_decoding()
        calib: dict[str, CameraCalibration] = {}
        for cam in names:
            if (folder / "cameras" / cam / "calibration.json").exists():
                calib[cam] = read_calibration(folder / "cameras" / cam / "calibration.json")
        markers: MarkerMap | None = (
            read_markers(folder / "markers.yaml") if (folder / "markers.yaml").exists() else None
        )

        be = create_backend(backend, backend_options) if isinstance(backend, str) else backend
        inp = PerceptionInput(folder, fps, n, rgb, depth, calib, markers)
        det = be.detect(inp)
    except BaseException:
        for stream in streams:
            stream.close()  # stops decoding: a bad source's frames are not kept
        raise
    for stream in streams:
        stream.end_perception()  # the writer's pass gets the frames perception decoded
    tracks = det.tracks
    if tracks.num_frames != n:
        raise GfvlaError(f"{folder}: perception gave {tracks.num_frames} frames for a {n}-frame video")
    hs = demo_hand_state(tracks, det.openness, unknown_gripper)
    rate = {name: float(tracks.valid[:, j].mean()) for j, name in enumerate(tracks.names)}
    metadata = {k: meta[k] for k in ("task", "seed", "source", "cameras") if k in meta}
    metadata.update(det.notes)
    metadata.update(hand_valid=hs.hand_valid, hand_entities=hs.hand_entities, openness=det.openness)
    return SourceEpisode(
        source=folder,
        source_sha256=folder_sha256(folder),
        kind="demo",
        fps=fps,
        timestamps=np.arange(n, dtype=np.float64) / fps,
        instruction=read_instruction(folder, meta),
        tracks=tracks,
        state=hs.state,
        action=hs.action,
        cameras=rgb,
        depth=depth,
        calibration=calib,
        perception=be.name,
        detection_rate=rate,
        metadata=metadata,
    )


def read_meta(folder: Path) -> dict:
    path = folder / "meta.json"
    if not folder.is_dir():
        raise GfvlaError(f"{folder}: no such demonstration folder")
    if not path.exists():
        raise GfvlaError(
            f"{path}: missing; a demo folder needs meta.json with fps and num_frames (docs/raw_formats.md)"
        )
    meta = read_document(path, "json")
    for key in ("fps", "num_frames"):
        if not isinstance(meta.get(key), (int, float)) or meta[key] <= 0:
            raise GfvlaError(f"{path}: needs a positive number {key!r}, got {meta.get(key)!r}")
    fmt = meta.get("format", DEMO_FORMAT)
    if fmt != DEMO_FORMAT:
        raise GfvlaError(
            f"{path}: format {fmt!r} is not {DEMO_FORMAT!r}; convert the folder to the documented layout"
        )
    return meta


def read_instruction(folder: Path, meta: dict) -> str:
    path = folder / "instruction.txt"
    text = path.read_text().strip() if path.exists() else str(meta.get("instruction", "")).strip()
    if not text:
        raise GfvlaError(
            f"{folder}: no instruction; write it to instruction.txt or meta.json's 'instruction'"
        )
    return text


def open_rgb(cdir: Path, n: int) -> FrameSource:
    if (cdir / "rgb.mp4").exists():
        return VideoFrames.open(cdir / "rgb.mp4", n)
    if (cdir / "rgb").is_dir():
        return ImageFolderFrames.open(cdir / "rgb", n)
    raise GfvlaError(f"{cdir}: no rgb.mp4 and no rgb/ image folder; add the camera's video")


def read_calibration(path: Path) -> CameraCalibration:
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise GfvlaError(
            f"{path}: is not valid JSON ({exc.msg} at line {exc.lineno}); fix the file"
        ) from None
    missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in doc]
    if missing:
        raise GfvlaError(f"{path}: missing {missing}; calibration needs width, height, fx, fy, cx, cy")
    try:
        given = doc.get("T_world_camera") is not None
        T = np.asarray(doc["T_world_camera"], dtype=np.float64).reshape(4, 4) if given else None
        dist = tuple(float(x) for x in doc.get("distortion", [0.0] * 5))
        c = CameraCalibration(
            int(doc["width"]),
            int(doc["height"]),
            float(doc["fx"]),
            float(doc["fy"]),
            float(doc["cx"]),
            float(doc["cy"]),
            dist,
            T,
            float(doc.get("depth_scale_m", 0.001)),
            extrinsics="calibration.json" if given else "unknown",
        )
    except (TypeError, ValueError):
        raise GfvlaError(
            f"{path}: intrinsics must be numbers and T_world_camera a 4x4 row-major matrix"
        ) from None
    if T is not None and not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-4):
        raise GfvlaError(
            f"{path}: T_world_camera's rotation is not orthonormal; give the camera pose as a rigid 4x4"
        )
    return c


def folder_sha256(folder: Path) -> str:
    """Hash of every file the converter may read (ground_truth/ excluded), paths included, streamed."""
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder)
        if not p.is_file() or rel.parts[0] == "ground_truth":
            continue
        h.update(str(rel).encode() + b"\0")
        with p.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()
