"""Perception quality against ground truth: per entity, how often it was detected and how far off it was."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from gfvla_conversion.episode import SourceEpisode
from gfvla_conversion.perception.geometry import EULER
from gfvla_data.tracks import Tracks


@dataclass
class EntityReport:
    entity: str
    frames: int  # frames where the ground truth has the entity
    detection_rate: float  # fraction of those frames with a detection
    median_position_error_m: float  # over detected frames (NaN if none)
    p90_position_error_m: float
    median_rotation_error_rad: float


@dataclass
class PerceptionReport:
    entities: dict[str, EntityReport]
    missing: list[str]  # ground-truth entities that perception does not have at all

    def summary(self) -> str:
        rows = [f"{e.entity:>16}  det {e.detection_rate:6.1%}  pos med {1000 * e.median_position_error_m:6.1f} mm  "
                f"p90 {1000 * e.p90_position_error_m:6.1f} mm  rot med {np.degrees(e.median_rotation_error_rad):5.1f} deg"
                for e in self.entities.values()]
        rows += [f"{m:>16}  not tracked by this back-end" for m in self.missing]
        return "\n".join(rows)


def perception_report(episode: SourceEpisode | Tracks, gt_tracks: Tracks) -> PerceptionReport:
    """Compare detected tracks with ground truth frame by frame (matched on frame_index, entities by name)."""
    est = episode.tracks if isinstance(episode, SourceEpisode) else episode
    common, ei, gi = np.intersect1d(est.frame_index, gt_tracks.frame_index, return_indices=True)
    out: dict[str, EntityReport] = {}
    missing: list[str] = []
    for g, name in enumerate(gt_tracks.names):
        if name not in est.names:
            missing.append(name)
            continue
        j = est.names.index(name)
        gt_ok = gt_tracks.valid[gi, g]
        det = est.valid[ei, j] & gt_ok
        frames = int(gt_ok.sum())
        if det.any():
            dp = np.linalg.norm(est.position[ei, j][det] - gt_tracks.position[gi, g][det], axis=1)
            r_est = Rotation.from_euler(EULER, est.orientation[ei, j][det])
            r_gt = Rotation.from_euler(EULER, gt_tracks.orientation[gi, g][det])
            dr = (r_est.inv() * r_gt).magnitude()
            med, p90, rot = float(np.median(dp)), float(np.percentile(dp, 90)), float(np.median(dr))
        else:
            med = p90 = rot = float("nan")
        out[name] = EntityReport(name, frames, float(det.sum() / frames) if frames else 0.0, med, p90, rot)
    return PerceptionReport(out, missing)
