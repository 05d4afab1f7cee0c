"""ArUco back-end: 6D poses of hands and objects from the printed markers listed in `markers.yaml`.

Per camera and frame: `cv2.aruco.ArucoDetector` (sub-pixel corners) finds the markers; each known marker's
pose comes from `solvePnPGeneric(..., SOLVEPNP_IPPE_SQUARE)`, which returns both solutions of the planar
ambiguity. A small or distant marker's two solutions reproject almost equally well (the "flip"), so among the
solutions within `ambiguity_ratio` of the best reprojection error we keep the one closest in rotation to that
marker's previous pose (temporal consistency). Where depth is present (registered to the RGB camera, z along
the optical axis), the marker pose comes from depth itself: points just inside the four corners,
back-projected with their depth, are aligned to the marker model (Kabsch), which has neither the flip nor
PnP's range error (range errors grow with distance; a near-frontal small marker's two IPPE solutions both tilt
by tens of degrees). When a corner has no depth, the depth at the marker centre still replaces the PnP range.
When some camera with depth sees an entity, only its depth-aided estimates are fused. Each marker gives an
entity pose `T_camera_marker @ inv(T_entity_marker)`, moved to the world with `T_world_camera`; the estimates
of all markers of an entity in all cameras are fused (weighted by confidence, rotation outliers dropped).

Confidence (heuristic, in [0, 1]): min(1, side_px / 40) / (1 + reprojection_error_px), halved when the flip
could not be resolved (two near-equal solutions and no previous pose).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gfvla_conversion.common.episode import CameraCalibration
from gfvla_conversion.perception.base import Detections, PerceptionInput, detections_from_arrays
from gfvla_conversion.perception.geometry import (
    angle_between,
    from_rvec,
    fuse_pose_groups,
    invert,
    pose6_many,
    undistort_pixel,
)
from gfvla_conversion.perception.marker_depth import depth_marker_poses, marker_sides, median_depths
from gfvla_conversion.perception.markers import MarkerMap
from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import Entity


@dataclass
class MarkerObservation:
    entity: str
    T_world_entity: np.ndarray
    confidence: float
    depth_aided: bool = False  # the range (and the flip choice) came from a depth image


@dataclass
class ArucoBackend:
    name: str = "aruco"
    ambiguity_ratio: float = (
        2.0  # solutions within this factor of the best reprojection error count as ambiguous
    )
    memory_frames: int = 15  # how long a marker's last pose is trusted for resolving the flip
    use_depth: bool = True
    depth_tolerance: float = (
        0.25  # depth farther than this fraction from the PnP range is an occluder: ignored
    )
    threads: int = 2  # cameras processed at once

    def entities(self, source: Path) -> list[Entity]:
        from gfvla_conversion.perception.markers import read_markers

        return [Entity(n, k, lab) for n, k, lab in read_markers(Path(source) / "markers.yaml").entities()]

    def detect(self, inp: PerceptionInput) -> Detections:
        if inp.markers is None:
            raise GfvlaError(f"{inp.source}: the aruco back-end needs markers.yaml (see docs/perception.md)")
        per_frame: list[list[MarkerObservation]] = [[] for _ in range(inp.num_frames)]
        for cam in inp.cameras:
            if inp.calibration.get(cam) is None:
                raise GfvlaError(
                    f"{inp.source}/cameras/{cam}: no calibration.json; the aruco back-end needs the "
                    "camera's intrinsics and T_world_camera"
                )

        def one_camera(cam: str) -> list[list[MarkerObservation]]:
            depth = inp.depth.get(cam) if self.use_depth else None
            return list(self.detect_camera(inp.cameras[cam], depth, inp.calibration[cam], inp.markers))

        # Cameras are independent (decoding, detection and PnP release the GIL in PyAV and OpenCV): one thread
        # each. Results are merged in camera order, so the output does not depend on the threads' timing.
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(
            max_workers=max(1, min(self.threads, len(inp.cameras))), thread_name_prefix="aruco"
        ) as pool:
            for per_camera in pool.map(one_camera, list(inp.cameras)):
                for i, obs in enumerate(per_camera[: inp.num_frames]):
                    per_frame[i].extend(obs)
        entities = [Entity(n, k, lab) for n, k, lab in inp.markers.entities()]
        return fuse_observations(entities, per_frame, inp.fps, str(inp.source), self.name)

    def detect_camera(self, frames, depth, calib: CameraCalibration, markers: MarkerMap):
        """Yield, per frame of one camera, the entity pose estimates from each known marker seen."""
        import cv2

        detector = aruco_detector(markers.dictionary)
        K, dist = calib.K, np.asarray(calib.distortion, dtype=np.float64)
        tracker = FlipResolver(self.ambiguity_ratio, self.memory_frames)
        T_world_camera = calib.world_from_camera("the aruco back-end")
        models = {mid: _marker_model(spec.size_m) for mid, spec in markers.markers.items()}
        T_marker_entity = {mid: invert(spec.T_entity_marker) for mid, spec in markers.markers.items()}
        depth_iter = iter(depth) if depth is not None else None
        for i, rgb in enumerate(frames):
            d = next(depth_iter, None) if depth_iter is not None else None
            corners, ids, _ = detector.detectMarkers(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
            seen: list[tuple[int, np.ndarray, list[np.ndarray], np.ndarray]] = []
            for c, mid in zip(corners, ids.reshape(-1) if ids is not None else []):
                if int(mid) not in markers.markers:
                    continue  # a marker that is not in the map (another setup's, or a false detection)
                c = c.reshape(4, 2).astype(np.float64)
                sols, errs = marker_solutions(models[int(mid)], c, K, dist)
                if sols:  # else a degenerate view (corners on a line, a marker seen edge-on): no pose
                    seen.append((int(mid), c, sols, errs))
            if not seen:
                yield []
                continue
            quads = np.stack([c for _, c, _, _ in seen])
            sides = marker_sides(quads)
            T_depths: list[np.ndarray | None] = [None] * len(seen)
            if d is not None:
                # The marker plane seen by the depth camera: no flip, no range error (all markers at once).
                ranges = np.array([sols[int(np.argmin(errs))][2, 3] for _, _, sols, errs in seen])
                T_depths = depth_marker_poses(
                    np.stack([models[mid] for mid, _, _, _ in seen]),
                    quads,
                    ranges,
                    d,
                    calib.depth_scale_m,
                    K,
                    dist,
                    self.depth_tolerance,
                )
            out: list[MarkerObservation] = []
            for (mid, c, sols, errs), side, T_depth in zip(seen, sides, T_depths):
                aided = False
                if T_depth is not None:
                    T_cm, ambiguous, aided = T_depth, False, True
                    tracker.remember(mid, i, T_cm)
                else:
                    T_cm, ambiguous = tracker.choose(mid, i, sols, errs)
                    if d is not None:
                        T_cm, aided = self._refine_with_depth(
                            T_cm, c, float(side), d, calib.depth_scale_m, K, dist
                        )
                        ambiguous = ambiguous and not aided
                conf = marker_confidence(float(side), float(errs.min()), ambiguous)
                T_we = T_world_camera @ T_cm @ T_marker_entity[mid]
                if not np.all(np.isfinite(T_we)):
                    continue
                out.append(MarkerObservation(markers.markers[mid].entity, T_we, conf, aided))
            yield out

    def _refine_with_depth(
        self,
        T_cm: np.ndarray,
        corners: np.ndarray,
        side: float,
        depth: np.ndarray,
        scale: float,
        K: np.ndarray,
        dist: np.ndarray,
    ) -> tuple[np.ndarray, bool]:
        """PnP's pose with its range replaced by the depth at the marker centre (when that depth is plausible)."""
        centre = _diagonal_intersection(corners)
        z = float(median_depths(depth, centre[None], np.array([max(1, int(side / 8))]), scale)[0])
        z_pnp = T_cm[2, 3]
        if not np.isfinite(z) or abs(z - z_pnp) > self.depth_tolerance * z_pnp:
            return T_cm, False
        T = T_cm.copy()
        T[:3, 3] = undistort_pixel(centre[0], centre[1], K, dist) * z
        return T, True


def aruco_detector(dictionary: str):
    """OpenCV's ArUco detector for `dictionary` with sub-pixel corner refinement (~2x better poses than the
    contour corners). The adaptive-threshold passes stay at OpenCV's three (windows of 3, 13 and 23 px): two
    passes made detection ~1.3x faster but lost 7 of 12,660 entity-frames on two letter_R demos (markers 12-32
    px wide), and one pass loses 7 % of the markers."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params)


def _marker_model(size_m: float) -> np.ndarray:
    """A square marker's corners in its own frame (OpenCV's order: top-left, top-right, bottom-right, bottom-left)."""
    s = size_m / 2
    return np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]], dtype=np.float64)


def marker_solutions(
    obj: np.ndarray, corners: np.ndarray, K: np.ndarray, dist: np.ndarray
) -> tuple[list[np.ndarray], np.ndarray]:
    """IPPE's (up to two) marker poses in the camera with their reprojection errors (px), finite ones only.

    For near-degenerate corner sets (a marker nearly edge-on or a few pixels wide) `solvePnPGeneric` can
    return a NaN pose with a NaN error, or a finite pose with a NaN error; neither may become a NaN confidence
    (it poisons the weighted fusion) or cost the frame its other, good pose. A non-finite error of a finite
    pose is recomputed with `projectPoints`."""
    import cv2

    try:
        n, rvecs, tvecs, cv_errs = cv2.solvePnPGeneric(obj, corners, K, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    except cv2.error:
        return [], np.zeros(0)
    cv_errs = np.asarray(cv_errs if cv_errs is not None else [np.nan] * int(n), dtype=float).reshape(-1)
    sols, errs = [], []
    for k in range(int(n)):
        rvec, tvec = np.asarray(rvecs[k], np.float64).reshape(3), np.asarray(tvecs[k], np.float64).reshape(3)
        if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))) or tvec[2] <= 0:
            continue  # not a pose in front of the camera
        err = float(cv_errs[k]) if k < len(cv_errs) else float("nan")
        if not np.isfinite(err):
            proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
            # OpenCV's own definition (RMS over the 2N coordinates), so thresholds and confidences are unchanged.
            err = float(np.sqrt(np.sum((proj.reshape(-1, 2) - corners) ** 2) / (2 * len(corners))))
        if not np.isfinite(err):
            continue
        sols.append(from_rvec(rvec, tvec))
        errs.append(err)
    return sols, np.asarray(errs, dtype=float)


def marker_confidence(side_px: float, reprojection_px: float, ambiguous: bool) -> float:
    """The documented heuristic, in [0, 1] and finite for any input (a non-finite part gives 0)."""
    if not (np.isfinite(side_px) and np.isfinite(reprojection_px)) or side_px <= 0:
        return 0.0
    conf = min(1.0, side_px / 40.0) / (1.0 + max(0.0, reprojection_px))
    return conf * (0.5 if ambiguous else 1.0)


class FlipResolver:
    """Keeps each marker's last chosen pose to pick between IPPE's two planar solutions."""

    def __init__(self, ambiguity_ratio: float, memory_frames: int) -> None:
        self.ratio = ambiguity_ratio
        self.memory = memory_frames
        self.last: dict[int, tuple[int, np.ndarray]] = {}

    def choose(
        self, marker: int, frame: int, sols: list[np.ndarray], errs: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        best = int(np.argmin(errs))
        close = [k for k in range(len(sols)) if errs[k] <= max(self.ratio * errs[best], errs[best] + 0.05)]
        prev = self.last.get(marker)
        ambiguous = False
        if len(close) > 1:
            if prev is not None and frame - prev[0] <= self.memory:
                best = min(close, key=lambda k: angle_between(sols[k][:3, :3], prev[1]))
            else:
                ambiguous = True
        self.last[marker] = (frame, sols[best][:3, :3])
        return sols[best], ambiguous

    def remember(self, marker: int, frame: int, T: np.ndarray) -> None:
        """A pose known from elsewhere (depth) becomes the reference for the next ambiguous frame."""
        self.last[marker] = (frame, T[:3, :3])


def _pose_from_depth(
    obj: np.ndarray,
    corners: np.ndarray,
    depth_m: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    T_pnp: np.ndarray,
    tolerance: float,
) -> np.ndarray | None:
    """One marker's pose from depth in metres (`marker_depth.depth_marker_poses` for a single marker)."""
    return depth_marker_poses(
        obj[None],
        np.asarray(corners, dtype=np.float64)[None],
        np.array([T_pnp[2, 3]]),
        depth_m,
        1.0,
        K,
        dist,
        tolerance,
    )[0]


def _diagonal_intersection(c: np.ndarray) -> np.ndarray:
    """Image of the marker centre: where the diagonals cross (exact under perspective, unlike the corner mean)."""
    p, r = c[0], c[2] - c[0]
    q, s = c[1], c[3] - c[1]
    denom = r[0] * s[1] - r[1] * s[0]
    if abs(denom) < 1e-9:
        return c.mean(axis=0)
    t = ((q - p)[0] * s[1] - (q - p)[1] * s[0]) / denom
    return p + t * r


def fuse_observations(
    entities: list[Entity], per_frame: list[list[MarkerObservation]], fps: float, source: str, name: str
) -> Detections:
    t_count, e_count = len(per_frame), len(entities)
    index = {e.name: j for j, e in enumerate(entities)}
    poses, weights, groups = [], [], []
    for i, obs in enumerate(per_frame):
        by_entity: dict[str, list[MarkerObservation]] = {}
        for o in obs:
            by_entity.setdefault(o.entity, []).append(o)
        for ent, group in by_entity.items():
            aided = [o for o in group if o.depth_aided]
            # A depth-aided estimate has an exact range; RGB-only ranges of small markers run long (blurred
            # corners shrink the marker), so they only count where no camera with depth saw the entity.
            for o in aided or group:
                poses.append(o.T_world_entity)
                weights.append(o.confidence)
                groups.append(i * e_count + index[ent])
    pos = np.full((t_count * e_count, 3), np.nan)
    ori = np.full((t_count * e_count, 3), np.nan)
    conf = np.zeros(t_count * e_count)
    if poses:
        g = np.asarray(groups, dtype=np.int64)
        fused = fuse_pose_groups(np.stack(poses), np.asarray(weights), g, t_count * e_count)
        seen = np.unique(g)
        pos[seen], ori[seen] = pose6_many(fused[seen])
        np.maximum.at(conf, g, np.asarray(weights, dtype=float))
    shape = (t_count, e_count)
    return detections_from_arrays(
        entities,
        fps,
        pos.reshape(*shape, 3),
        ori.reshape(*shape, 3),
        conf.reshape(shape),
        source,
        notes={"perception": name},
    )
