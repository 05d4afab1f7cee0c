"""Detection rate and position error of perceived entity poses against ground truth, pooled or per entity.

The callers line up frames and entities their own way (`quality` from the stored scene graphs, the perception
report from two `Tracks`) and hand over (frames x entities) arrays; what counts and how it is pooled is
decided here once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DetectionScore:
    counted: int  # entity-frames where the truth has the entity (the rate's denominator)
    detected: np.ndarray  # (counted,) bool: perception had a pose there
    position_errors_m: np.ndarray  # one per detected entity-frame

    @property
    def detection_rate(self) -> float:
        return float(np.count_nonzero(self.detected) / self.counted) if self.counted else 0.0

    @property
    def median_position_error_m(self) -> float:
        return float(np.median(self.position_errors_m)) if len(self.position_errors_m) else float("nan")


def detection_scores(
    counted: np.ndarray,
    detected: np.ndarray,
    position: np.ndarray,
    truth_position: np.ndarray,
    *,
    per_entity: bool,
) -> list[DetectionScore]:
    """Scores of (frames, entities) arrays: `counted` where the truth has the entity, `detected` where
    perception has a pose, `position` / `truth_position` (frames, entities, 3) in metres. `per_entity=True`:
    one score per entity column; False: one score pooled over every entity-frame (entities weighted by their
    counted frames)."""
    counted = np.asarray(counted, bool)
    hit = np.asarray(detected, bool) & counted
    error = np.linalg.norm(np.subtract(position, truth_position), axis=-1)  # in the inputs' own precision
    groups = [np.s_[:, e] for e in range(counted.shape[1])] if per_entity else [np.s_[...]]
    return [
        DetectionScore(int(np.count_nonzero(counted[g])), hit[g][counted[g]], error[g][hit[g]])
        for g in groups
    ]
