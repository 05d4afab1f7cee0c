"""Perception quality against ground truth: per entity, how often it was detected and how far off it was."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from gfvla_conversion.common.episode import SourceEpisode
from gfvla_conversion.perception.geometry import EULER
from gfvla_conversion.perception.perception_quality import detection_scores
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
        rows = [
            f"{e.entity:>16}  det {e.detection_rate:6.1%}  pos med {1000 * e.median_position_error_m:6.1f} "
            "mm  "
            f"p90 {1000 * e.p90_position_error_m:6.1f} mm  rot med "
            f"{np.degrees(e.median_rotation_error_rad):5.1f} deg"
            for e in self.entities.values()
        ]
        rows += [f"{m:>16}  not tracked by this back-end" for m in self.missing]
        return "\n".join(rows)


def perception_report(episode: SourceEpisode | Tracks, gt_tracks: Tracks) -> PerceptionReport:
    """Compare detected tracks with ground truth frame by frame (matched on frame_index, entities by name)."""
    est = episode.tracks if isinstance(episode, SourceEpisode) else episode
    common, ei, gi = np.intersect1d(est.frame_index, gt_tracks.frame_index, return_indices=True)
    missing = [name for name in gt_tracks.names if name not in est.names]
    names = [name for name in gt_tracks.names if name not in missing]
    ej = [est.names.index(n) for n in names]
    gj = [gt_tracks.names.index(n) for n in names]
    gt_ok = gt_tracks.valid[np.ix_(gi, gj)]
    found = est.valid[np.ix_(ei, ej)]
    scores = detection_scores(
        gt_ok, found, est.position[np.ix_(ei, ej)], gt_tracks.position[np.ix_(gi, gj)], per_entity=True
    )
    out: dict[str, EntityReport] = {}
    for k, (name, score) in enumerate(zip(names, scores)):
        if len(score.position_errors_m):
            det = found[:, k] & gt_ok[:, k]
            r_est = Rotation.from_euler(EULER, est.orientation[ei, ej[k]][det])
            r_gt = Rotation.from_euler(EULER, gt_tracks.orientation[gi, gj[k]][det])
            p90 = float(np.percentile(score.position_errors_m, 90))
            rot = float(np.median((r_est.inv() * r_gt).magnitude()))
        else:
            p90 = rot = float("nan")
        out[name] = EntityReport(
            name, score.counted, score.detection_rate, score.median_position_error_m, p90, rot
        )
    return PerceptionReport(out, missing)
