"""Synthetic marker demonstrations with known poses, for measuring perception (tests, `perception_report`).

Renders ArUco markers (cv2.aruco.generateImageMarker, with a white quiet zone) by a projective warp into a
textured table image seen by a pinhole camera of known K, plus exact plane depth (uint16 mm), and writes a
demo folder in the documented layout (docs/raw_formats.md) with ground_truth/tracks.parquet.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gfvla_conversion.common.episode import CameraCalibration
from gfvla_conversion.perception.geometry import from_pose6, invert, transform
from gfvla_data.tracks import Entity, Tracks, make_tracks, write_tracks
from gfvla_dataset.video_writer import H264Writer

QUIET_ZONE = 0.25  # white margin around the printed marker, as a fraction of its side


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_world_camera of an OpenCV camera (x right, y down, z forward) at `eye` looking at `target`."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return transform(np.stack([x, y, z], axis=1), eye)


@dataclass
class SyntheticMarker:
    id: int
    entity: str
    kind: str
    size_m: float
    T_entity_marker: np.ndarray = field(default_factory=lambda: transform(np.eye(3), [0, 0, 0.01]))


@dataclass
class SyntheticScene:
    calibration: CameraCalibration
    markers: list[SyntheticMarker]
    tracks: Tracks  # ground truth, world frame
    dictionary: str = "DICT_4X4_50"


def default_scene(
    num_frames: int = 60,
    fps: float = 30.0,
    seed: int = 0,
    hand_marker_m: float = 0.04,
    object_marker_m: float = 0.05,
    eye=(0.0, -0.30, 0.50),
) -> SyntheticScene:
    """Two hands and one block moving smoothly over a table, seen from above-front."""
    rng = np.random.default_rng(seed)
    w, h = 640, 480
    calib = CameraCalibration(w, h, 600.0, 600.0, 319.5, 239.5, T_world_camera=look_at(eye, (0, 0.02, 0)))
    t = np.arange(num_frames) / fps
    ph = rng.uniform(0, 2 * np.pi, 3)
    pos = np.zeros((num_frames, 3, 3))
    ori = np.zeros((num_frames, 3, 3))
    pos[:, 0] = np.stack(
        [-0.12 + 0.04 * np.sin(2 * t + ph[0]), 0.03 * np.cos(1.5 * t), 0.10 + 0.03 * np.sin(t)], 1
    )
    pos[:, 1] = np.stack(
        [0.12 + 0.04 * np.sin(1.7 * t + ph[1]), 0.03 * np.sin(1.3 * t), 0.12 + 0.02 * np.cos(t)], 1
    )
    pos[:, 2] = np.stack([0.02 * np.sin(t + ph[2]), 0.05 + 0.0 * t, 0.025 + 0.0 * t], 1)
    ori[:, 0] = np.stack([0.25 * np.sin(t), 0.2 * np.cos(1.2 * t), 0.5 * np.sin(0.8 * t)], 1)
    ori[:, 1] = np.stack([0.2 * np.cos(t), -0.25 * np.sin(t), -0.4 + 0.3 * np.sin(t)], 1)
    ori[:, 2] = np.stack([0 * t, 0 * t, 0.3 * np.sin(0.5 * t)], 1)
    ents = [
        Entity("left_hand", "hand", "hand"),
        Entity("right_hand", "hand", "hand"),
        Entity("red_cube", "object", "cube"),
    ]
    gt = make_tracks(ents, pos, fps, orientation=ori, source="<synthetic>")
    markers = [
        SyntheticMarker(0, "left_hand", "hand", hand_marker_m),
        SyntheticMarker(1, "right_hand", "hand", hand_marker_m),
        SyntheticMarker(2, "red_cube", "object", object_marker_m, transform(np.eye(3), [0, 0, 0.025])),
    ]  # top face of a 5 cm cube
    return SyntheticScene(calib, markers, gt)


def _background(h: int, w: int, seed: int) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.uniform(0, 255, (h // 8, w // 8)).astype(np.float32), (0, 0), 2)
    noise = cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)
    base = 120 + 0.25 * (noise - noise.mean())
    return np.clip(np.stack([base, base * 0.95, base * 0.85], axis=2), 0, 255).astype(np.uint8)


def _plane_depth(K: np.ndarray, h: int, w: int, T_cam_plane: np.ndarray) -> np.ndarray:
    """Per-pixel z (camera frame) of the plane z=0 of `T_cam_plane`; inf where the ray misses it."""
    n = T_cam_plane[:3, 2]
    p = T_cam_plane[:3, 3]
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    dx, dy = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    denom = n[0] * dx + n[1] * dy + n[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (n @ p) / denom
    return np.where((z > 0) & np.isfinite(z), z, np.inf)


def render_frame(
    scene: SyntheticScene,
    i: int,
    background: np.ndarray,
    marker_images: dict[int, np.ndarray],
    noise_std: float = 2.0,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """RGB (H, W, 3) uint8 and depth (H, W) uint16 mm of frame i."""
    import cv2

    c = scene.calibration
    K, h, w = c.K, c.height, c.width
    T_cw = invert(c.T_world_camera)
    rgb = background.copy()
    depth = _plane_depth(K, h, w, T_cw)  # the table, world z = 0
    # Far markers first so that nearer ones occlude them.
    items = []
    for m in scene.markers:
        j = scene.tracks.entity_index(m.entity)
        T_we = from_pose6(scene.tracks.position[i, j], scene.tracks.orientation[i, j])
        T_cm = T_cw @ T_we @ m.T_entity_marker
        items.append((T_cm[2, 3], m, T_cm))
    for _, m, T_cm in sorted(items, key=lambda x: -x[0]):
        img = marker_images[m.id]
        side = img.shape[0]
        half = m.size_m / 2 * (1 + 2 * QUIET_ZONE)
        obj = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]])
        rvec, _ = cv2.Rodrigues(T_cm[:3, :3])
        proj, _ = cv2.projectPoints(obj, rvec, T_cm[:3, 3], K, np.zeros(5))
        src = np.array([[0, 0], [side, 0], [side, side], [0, side]], dtype=np.float32)
        H = cv2.getPerspectiveTransform(src, proj.reshape(4, 2).astype(np.float32))
        warped = cv2.warpPerspective(img, H, (w, h), flags=cv2.INTER_AREA)
        mask = cv2.warpPerspective(np.ones((side, side), np.float32), H, (w, h), flags=cv2.INTER_LINEAR)
        plane = _plane_depth(K, h, w, T_cm)
        inside = mask > 0.5
        rgb = (rgb * (1 - mask[..., None]) + warped[..., None] * mask[..., None]).astype(np.uint8)
        depth = np.where(inside, plane, depth)
    rng = rng or np.random.default_rng(i)
    rgb = np.clip(rgb + rng.normal(0, noise_std, rgb.shape), 0, 255).astype(np.uint8)
    depth_mm = np.where(np.isfinite(depth), np.round(depth * 1000.0), 0).clip(0, 65535).astype(np.uint16)
    return rgb, depth_mm


def marker_images(scene: SyntheticScene, pixels: int = 240) -> dict[int, np.ndarray]:
    import cv2

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, scene.dictionary))
    out = {}
    for m in scene.markers:
        inner = cv2.aruco.generateImageMarker(d, m.id, pixels)
        pad = int(round(pixels * QUIET_ZONE))
        out[m.id] = cv2.copyMakeBorder(inner, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    return out


def write_demo(
    scene: SyntheticScene,
    folder: str | Path,
    camera: str = "top",
    video: bool = True,
    depth: bool = True,
    calibration: bool = True,
    instruction: str = "stack the red cube",
) -> Path:
    """Write the scene as a demo folder (RGB as H.264 MP4, or PNGs when `video` is False)."""
    import cv2

    folder = Path(folder)
    cdir = folder / "cameras" / camera
    cdir.mkdir(parents=True, exist_ok=True)
    n, fps = scene.tracks.num_frames, scene.tracks.fps
    c = scene.calibration
    meta = {
        "format": "gfvla.demo/1",
        "fps": fps,
        "num_frames": n,
        "task": "synthetic",
        "instruction": instruction,
        "cameras": [camera],
        "seed": 0,
        "source": "gfvla_conversion.perception.synthetic",
    }
    (folder / "meta.json").write_text(json.dumps(meta))
    (folder / "instruction.txt").write_text(instruction + "\n")
    import yaml

    (folder / "markers.yaml").write_text(
        yaml.safe_dump(
            {
                "dictionary": scene.dictionary,
                "markers": [
                    {
                        "id": m.id,
                        "entity": m.entity,
                        "kind": m.kind,
                        "label": scene.tracks.entities[scene.tracks.entity_index(m.entity)].label,
                        "size_m": m.size_m,
                        "T_entity_marker": m.T_entity_marker.tolist(),
                    }
                    for m in scene.markers
                ],
            }
        )
    )
    if calibration:
        (cdir / "calibration.json").write_text(
            json.dumps(
                {
                    "width": c.width,
                    "height": c.height,
                    "fx": c.fx,
                    "fy": c.fy,
                    "cx": c.cx,
                    "cy": c.cy,
                    "distortion": list(c.distortion),
                    "T_world_camera": c.T_world_camera.tolist(),
                    "depth_scale_m": 0.001,
                }
            )
        )
    bg = _background(c.height, c.width, 0)
    imgs = marker_images(scene)
    if depth:
        (cdir / "depth").mkdir(exist_ok=True)
    if not video:
        (cdir / "rgb").mkdir(exist_ok=True)
    writer = H264Writer(cdir / "rgb.mp4", c.width, c.height, fps, preset="veryfast") if video else None
    try:
        for i in range(n):
            rgb, d = render_frame(scene, i, bg, imgs)
            if writer:
                writer.write(rgb)
            else:
                cv2.imwrite(str(cdir / "rgb" / f"{i:06d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            if depth:
                cv2.imwrite(str(cdir / "depth" / f"{i:06d}.png"), d)
    finally:
        if writer:
            writer.close()
    (folder / "ground_truth").mkdir(exist_ok=True)
    write_tracks(scene.tracks, folder / "ground_truth" / "tracks.parquet")
    return folder
