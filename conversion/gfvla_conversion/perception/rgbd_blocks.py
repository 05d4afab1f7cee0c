"""rgbd_blocks back-end: coloured blocks on a table from RGB-D cameras, without markers or learned weights.

Per depth camera (registered to its RGB camera, with calibration.json):
1. the table plane from the first depth frame (RANSAC, `table_plane.py`); a camera that sees no dominant plane
   stops the demo with one line;
2. per frame, the pixels higher than `min_height_m` above the plane are matched to the colours of the object
   list (`objects.yaml`, `objects.py`) by hue (within `color_tolerance`) and saturation (within
   `saturation_tolerance`); anything else above the table (hands, skin, palm markers, grey) matches no object;
3. per object, the connected regions of its colour (8-connected, on every `stride`-th pixel): the region
   nearest the object's previous position in that camera (association by position and colour; the largest when
   there is none), joined by the regions of its colour within the object's diagonal of it (one block split by
   an occluder);
4. the region's 3D points give the pose (`block_pose.py`): position from the visible surface and the known
   size, yaw from the footprint's minimum-area rectangle, folded by the object's symmetry; a region that does
   not explain the object (a hand hides it across the line of sight, too little is visible) is masked, never
   filled in.

A view completed from the known size is masked where something nearer the camera borders the region (the part
not seen may be hidden by that, not by the block itself). An estimate that moved or turned faster than a hand
can (`max_speed_m_s`, `max_turn_deg_s`) since the object's last pose is dropped: pieces of a block cut by a hand
can fit its size at a wrong angle. The cameras' estimates of a frame are fused: estimates whose every side was
seen whole outrank completed ones;
positions are averaged with the confidences, the yaw is the most confident estimate's. Over the frames the yaw
stays continuous: among its symmetric equivalents it takes the one nearest the object's previous yaw.

Confidence (heuristic, in [0, 1]): the share of the known footprint seen (the product of the two seen extents
over the known ones). Hands are not tracked here: join a hand back-end (`rgbd_blocks+aruco` for palm markers,
`rgbd_blocks+mediapipe`).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from gfvla_conversion.common.episode import CameraCalibration
from gfvla_conversion.perception.base import Detections, PerceptionInput, detections_from_arrays
from gfvla_conversion.perception.block_pose import BlockEstimate, block_pose
from gfvla_conversion.perception.geometry import EULER, invert, undistort_pixels
from gfvla_conversion.perception.objects import (
    MIN_SATURATION,
    OBJECTS_FILE,
    SATURATION_TOLERANCE,
    ObjectList,
    channel_range,
    colour_features,
    read_objects,
)
from gfvla_conversion.perception.table_plane import TablePlane, fit_table_plane
from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import Entity


@dataclass(frozen=True)
class CameraGeometry:
    """What one depth camera needs per frame: rays of the sampled pixels and the table frame."""

    rays: np.ndarray  # (h, w, 3) float32 camera-frame rays (z = 1) of the sampled pixels
    pixel_index: np.ndarray  # (h * w,) each sampled pixel's index in the full image's flattened pixels
    ray_height: np.ndarray  # (h, w) float32: height above the table per metre of depth along each ray
    plane: TablePlane
    T_table_camera: np.ndarray
    T_world_table: np.ndarray
    camera: np.ndarray  # (3,) the camera's position in the table frame


@dataclass(frozen=True)
class CameraEstimate:
    camera: str
    estimate: BlockEstimate
    T_world_table: np.ndarray


@dataclass
class RgbdBlocksBackend:
    name: str = "rgbd_blocks"
    objects_file: str = OBJECTS_FILE  # the object list, relative to the demo folder
    stride: int = 2  # every stride-th pixel of rows and columns is used
    min_height_m: float = 0.006  # points at most this high above the plane are the table
    max_height_m: float = 0.4
    color_tolerance: float = 0.1  # largest hue distance of a pixel to its object's colour
    saturation_tolerance: float = SATURATION_TOLERANCE  # largest saturation difference
    min_saturation: float = MIN_SATURATION  # greyer pixels match nothing
    min_brightness: int = 40  # a pixel whose brightest channel is below this (0-255) is too dark to judge
    min_pixels: int = 12  # sampled pixels an object's region needs
    tolerance_m: float = 0.012  # an extent within this of the known one counts as seen whole
    memory_frames: int = 30  # how long an object's last pose is trusted for association and gating
    max_speed_m_s: float = 1.5  # an estimate farther than this allows from the last pose is another thing
    max_turn_deg_s: float = 360.0  # likewise for the yaw
    occluder_m: float = 0.015  # a neighbour this much nearer than the region hides part of it
    plane_inlier_m: float = 0.006
    plane_min_fraction: float = 0.3
    threads: int = 2  # cameras processed at once

    def entities(self, source: Path) -> list[Entity]:
        return [Entity(n, k, lab) for n, k, lab in read_objects(Path(source) / self.objects_file).entities()]

    def detect(self, inp: PerceptionInput) -> Detections:
        objects = read_objects(Path(inp.source) / self.objects_file)
        cams = [c for c in inp.cameras if c in inp.depth]
        if not cams:
            raise GfvlaError(
                f"{inp.source}: the rgbd_blocks back-end needs depth (cameras/<cam>/depth/ registered to "
                "rgb); record with a depth camera or use markers (--backend aruco)"
            )
        for cam in cams:
            if inp.calibration.get(cam) is None:
                raise GfvlaError(
                    f"{inp.source}/cameras/{cam}: no calibration.json; the rgbd_blocks back-end needs the "
                    "camera's intrinsics and T_world_camera"
                )

        def one_camera(cam: str) -> tuple[list[list[BlockEstimate | None]], np.ndarray, CameraGeometry]:
            return self.detect_camera(inp, cam, objects)

        with ThreadPoolExecutor(
            max_workers=max(1, min(self.threads, len(cams))), thread_name_prefix="rgbd"
        ) as pool:
            per_camera = list(pool.map(one_camera, cams))
        seen = np.any([colour_seen for _, colour_seen, _ in per_camera], axis=0)
        for o, was_seen in zip(objects.objects, seen):
            if not was_seen:
                raise GfvlaError(
                    f"{inp.source}/{self.objects_file}: {o.entity}'s colour {o.hex} was never seen above the "
                    f"table in {', '.join(cams)}; write the colour the camera sees (sample it from the video)"
                )
        per_frame = [
            [
                [
                    CameraEstimate(cam, est[i][j], geom.T_world_table)
                    for cam, (est, _, geom) in zip(cams, per_camera)
                    if i < len(est) and est[i][j] is not None
                ]
                for j in range(len(objects.objects))
            ]
            for i in range(inp.num_frames)
        ]
        pos, ori, conf = fuse_estimates(
            per_frame,
            objects,
            inp.fps,
            self.max_speed_m_s,
            np.radians(self.max_turn_deg_s),
            self.memory_frames,
        )
        entities = [Entity(n, k, lab) for n, k, lab in objects.entities()]
        notes = {
            "perception": self.name,
            "rgbd_blocks": {
                "cameras": cams,
                "objects": objects.source,
                "table_inlier_fraction": {
                    cam: round(geom.plane.inlier_fraction, 3) for cam, (_, _, geom) in zip(cams, per_camera)
                },
                "orientation_observed": "yaw only; roll and pitch are the table's",
            },
        }
        return detections_from_arrays(entities, inp.fps, pos, ori, conf, str(inp.source), notes=notes)

    def detect_camera(
        self, inp: PerceptionInput, cam: str, objects: ObjectList
    ) -> tuple[list[list[BlockEstimate | None]], np.ndarray, CameraGeometry]:
        """Per frame of camera `cam`, each object's estimate (None where not seen); which colours it saw."""
        calib = inp.calibration[cam]
        hue = np.stack([o.hue for o in objects.objects]).astype(np.float32)
        sat = np.array([o.saturation for o in objects.objects], np.float32)
        colour_seen = np.zeros(len(objects.objects), bool)
        last: dict[int, tuple[int, np.ndarray]] = {}  # object -> (frame, table-frame xy)
        out: list[list[BlockEstimate | None]] = []
        geom: CameraGeometry | None = None
        depth_iter = iter(inp.depth[cam])
        for i, rgb in enumerate(inp.cameras[cam]):
            if i >= inp.num_frames:
                break
            depth = next(depth_iter, None)
            if depth is None:
                out.append([None] * len(objects.objects))
                continue
            if geom is None:
                geom = self.camera_geometry(inp.source, cam, calib, depth)
            regions = self.colour_regions(rgb, depth, calib.depth_scale_m, geom, hue, sat)
            frame: list[BlockEstimate | None] = []
            for j, spec in enumerate(objects.objects):
                pts = regions.parts.get(j)
                if pts is None:
                    frame.append(None)
                    continue
                colour_seen[j] = True
                prev = last.get(j)
                prev_xy = prev[1] if prev is not None and i - prev[0] <= self.memory_frames else None
                region, pix = select_region(pts, prev_xy, float(np.hypot(*spec.size_m[:2])))
                est = block_pose(region, spec, geom.camera, self.tolerance_m)
                if est is not None and est.completed and occluded(pix, regions.depth, self.occluder_m):
                    est = None  # the part not seen may be hidden by something in front, not by the block
                if est is not None:
                    last[j] = (i, est.centre[:2])
                frame.append(est)
            out.append(frame)
        if geom is None:
            raise GfvlaError(
                f"{inp.source}/cameras/{cam}/depth: no depth frames; record depth or drop the folder"
            )
        return out, colour_seen, geom

    def camera_geometry(
        self, source: Path, cam: str, calib: CameraCalibration, depth: np.ndarray
    ) -> CameraGeometry:
        s = self.stride
        h, w = depth.shape
        v, u = np.mgrid[0:h:s, 0:w:s]
        rays = undistort_pixels(
            np.column_stack([u.ravel(), v.ravel()]), calib.K, np.asarray(calib.distortion)
        )
        rays = rays.reshape(*u.shape, 3)
        z = depth[::s, ::s].astype(np.float64) * calib.depth_scale_m
        good = z > 0
        plane = fit_table_plane(
            (rays * z[..., None])[good][:: max(1, int(good.sum()) // 20000)],
            inlier_m=self.plane_inlier_m,
            min_fraction=self.plane_min_fraction,
        )
        if plane is None:
            raise GfvlaError(
                f"{source}/cameras/{cam}/depth: no table plane found in the first depth frame (no plane holds "
                f"{self.plane_min_fraction:.0%} of the depth points); the camera must see the table the objects "
                "stand on"
            )
        T_world_camera = calib.world_from_camera(f"{source}/cameras/{cam}")
        T_camera_table = plane.table_frame(T_world_camera[0, :3])  # the world's x axis, in the camera frame
        T_table_camera = invert(T_camera_table)
        return CameraGeometry(
            rays.astype(np.float32),
            (v * w + u).ravel(),
            (rays @ plane.normal).astype(np.float32),
            plane,
            T_table_camera,
            T_world_camera @ T_camera_table,
            T_table_camera[:3, 3].copy(),
        )

    def colour_regions(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        scale: float,
        geom: CameraGeometry,
        hue: np.ndarray,
        saturation: np.ndarray,
    ) -> Regions:
        """Per object with enough pixels of its colour above the table: its connected regions (table-frame
        points and sampled-pixel indices), largest first."""
        import cv2

        s = self.stride
        z = depth[::s, ::s].astype(np.float32) * np.float32(scale)
        height = z * geom.ray_height + np.float32(geom.plane.offset)
        above = np.flatnonzero((z > 0) & (height > self.min_height_m) & (height < self.max_height_m))
        if above.size == 0:
            return Regions(z, {})
        colour = rgb.reshape(-1, 3)[geom.pixel_index[above]]  # only the sampled pixels above the table
        # Too dark or too grey matches nothing whatever its hue: dropped before the hue is computed (the
        # saturation bound a little looser than the one below, which stays the exact test).
        low, high = channel_range(colour)
        vivid = (high >= self.min_brightness) & (
            (high - low).astype(np.float32) >= np.float32(0.999 * self.min_saturation) * high
        )
        above, colour = above[vivid], colour[vivid]
        h, sat = colour_features(colour)
        dist2 = sum((h[:, None, c] - hue[None, :, c]) ** 2 for c in range(3))  # as in channel_range
        # Objects whose saturation is too far off do not compete (skin has the hue of orange, not its saturation).
        dist2[np.abs(sat[:, None] - saturation[None]) > self.saturation_tolerance] = np.inf
        nearest = np.argmin(dist2, axis=1)
        match = (dist2[np.arange(len(above)), nearest] < self.color_tolerance**2) & (
            sat >= self.min_saturation
        )
        width = z.shape[1]
        regions: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        for j in np.unique(nearest[match]):
            pix = above[match & (nearest == j)]
            if pix.size < self.min_pixels:
                continue
            rows, cols = pix // width, pix % width
            r0, c0 = rows.min(), cols.min()
            mask = np.zeros((rows.max() - r0 + 1, cols.max() - c0 + 1), np.uint8)
            mask[rows - r0, cols - c0] = 1
            _, labels = cv2.connectedComponents(mask, connectivity=8)
            lab = labels[rows - r0, cols - c0]
            p_cam = geom.rays.reshape(-1, 3)[pix] * z.reshape(-1)[pix, None]
            q = p_cam @ geom.T_table_camera[:3, :3].T.astype(np.float32) + geom.T_table_camera[:3, 3].astype(
                np.float32
            )
            counts = np.bincount(lab)
            order = np.argsort(-counts)
            parts = [
                (q[lab == k].astype(np.float64), pix[lab == k]) for k in order if k > 0 and counts[k] >= 4
            ]
            if parts:
                regions[int(j)] = parts
        return Regions(z, regions)


@dataclass(frozen=True)
class Regions:
    depth: np.ndarray  # (h, w) float32 metres of the sampled pixels, 0 = none
    parts: dict[int, list[tuple[np.ndarray, np.ndarray]]]  # object -> [(table-frame points, pixel indices)]


def select_region(
    parts: list[tuple[np.ndarray, np.ndarray]], prev_xy: np.ndarray | None, diagonal: float
) -> tuple[np.ndarray, np.ndarray]:
    """The points and pixels of one object from its colour's regions (largest first): the region nearest its
    previous position (the largest without one), with every region whose centre lies within the object's
    diagonal of it."""
    centres = np.array([p[:, :2].mean(axis=0) for p, _ in parts])
    seed = 0 if prev_xy is None else int(np.argmin(np.linalg.norm(centres - prev_xy, axis=1)))
    near = np.linalg.norm(centres - centres[seed], axis=1) <= diagonal
    kept = [part for part, keep in zip(parts, near) if keep]
    return np.concatenate([p for p, _ in kept]), np.concatenate([x for _, x in kept])


def occluded(
    pix: np.ndarray, depth: np.ndarray, margin_m: float, ring_px: int = 2, min_pixels: int = 3
) -> bool:
    """Whether something in front borders the region `pix` (sampled-pixel indices): at least `min_pixels` of the
    pixels within `ring_px` of it are nearer to the camera than the nearest of its own pixels around them by
    more than `margin_m`."""
    import cv2

    h, w = depth.shape
    rows, cols = pix // w, pix % w
    r0, r1 = max(0, rows.min() - ring_px - 1), min(h, rows.max() + ring_px + 2)
    c0, c1 = max(0, cols.min() - ring_px - 1), min(w, cols.max() + ring_px + 2)
    crop = depth[r0:r1, c0:c1]
    own = np.full(crop.shape, np.inf, np.float32)
    own[rows - r0, cols - c0] = crop[rows - r0, cols - c0]
    kernel = np.ones((2 * ring_px + 1, 2 * ring_px + 1), np.uint8)
    nearest_own = cv2.erode(own, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
    ring = np.isfinite(nearest_own) & ~np.isfinite(own) & (crop > 0)
    return int(np.count_nonzero(crop[ring] < nearest_own[ring] - margin_m)) >= min_pixels


def world_pose(c: CameraEstimate) -> tuple[np.ndarray, np.ndarray]:
    """A camera's estimate in the world: centre (3,) and roll/pitch/yaw (3,) (the table's roll and pitch)."""
    cos, sin = np.cos(c.estimate.yaw), np.sin(c.estimate.yaw)
    R = c.T_world_table[:3, :3] @ np.array([[cos, -sin, 0.0], [sin, cos, 0.0], [0.0, 0.0, 1.0]])
    return (c.T_world_table @ np.append(c.estimate.centre, 1.0))[:3], Rotation.from_matrix(R).as_euler(EULER)


def fuse_estimates(
    per_frame: list[list[list[CameraEstimate]]],
    objects: ObjectList,
    fps: float,
    max_speed_m_s: float,
    max_turn_rad_s: float,
    memory_frames: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World positions (T, E, 3), roll/pitch/yaw (T, E, 3) and confidences (T, E) of the cameras' estimates;
    NaN / 0 where no camera placed the object. An estimate that moved or turned faster than a hand can since
    the object's last pose (within `memory_frames`) is dropped: pieces of a block cut by a hand can fit its size
    at a wrong angle."""
    t_count, e_count = len(per_frame), len(objects.objects)
    pos = np.full((t_count, e_count, 3), np.nan)
    ori = np.full((t_count, e_count, 3), np.nan)
    conf = np.zeros((t_count, e_count))
    last: list[tuple[int, np.ndarray, float] | None] = [None] * e_count  # frame, position, yaw
    for i, frame in enumerate(per_frame):
        for j, cands in enumerate(frame):
            period = 2 * np.pi / objects.objects[j].symmetry
            poses = [(c, *world_pose(c)) for c in cands]
            prev = last[j] if last[j] is not None and i - last[j][0] <= memory_frames else None
            if prev is not None:
                dt = (i - prev[0]) / fps
                poses = [
                    (c, p, rpy)
                    for c, p, rpy in poses
                    if np.linalg.norm(p - prev[1]) <= max_speed_m_s * dt + 0.01
                    and abs((rpy[2] - prev[2] + period / 2) % period - period / 2)
                    <= max_turn_rad_s * dt + 0.05
                ]
            if not poses:
                continue
            whole = [x for x in poses if not x[0].estimate.completed]
            use = whole or poses
            w = np.array([max(c.estimate.confidence, 1e-6) for c, _, _ in use])
            rpy = use[int(np.argmax(w))][2].copy()
            if last[j] is not None:  # the symmetric equivalent nearest the previous yaw
                rpy[2] += period * np.round((last[j][2] - rpy[2]) / period)
            else:
                rpy[2] = (rpy[2] + period / 2) % period - period / 2
            pos[i, j] = (w[:, None] * np.stack([p for _, p, _ in use])).sum(axis=0) / w.sum()
            ori[i, j] = rpy
            conf[i, j] = float(w.max())
            last[j] = (i, pos[i, j].copy(), float(rpy[2]))
    return pos, ori, conf
