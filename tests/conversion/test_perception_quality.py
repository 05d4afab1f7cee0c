"""`detection_scores`: what counts toward the detection rate and the position error, pooled or per entity."""

from __future__ import annotations

import numpy as np

from gfvla_conversion.perception.perception_quality import detection_scores


def _case():
    # 4 frames x 2 entities; entity 1 is in the truth on 2 frames only
    counted = np.array([[1, 1], [1, 1], [1, 0], [1, 0]], bool)
    detected = np.array(
        [[1, 1], [0, 0], [1, 1], [1, 1]], bool
    )  # a detection where the truth lacks it never counts
    truth = np.zeros((4, 2, 3))
    position = np.zeros((4, 2, 3))
    position[:, 0, 0] = [0.001, 9.0, 0.003, 0.002]  # 9.0 where entity 0 was not detected: ignored
    position[:, 1, 2] = [0.010, 0.0, 5.0, 5.0]
    return counted, detected, position, truth


def test_per_entity():
    a, b = detection_scores(*_case(), per_entity=True)
    assert (a.counted, a.detection_rate, a.median_position_error_m) == (4, 0.75, 0.002)
    assert (b.counted, b.detection_rate, b.median_position_error_m) == (2, 0.5, 0.010)


def test_pooled_weights_entities_by_their_counted_frames():
    [pooled] = detection_scores(*_case(), per_entity=False)
    assert pooled.counted == 6 and pooled.detection_rate == 4 / 6  # not the mean of 0.75 and 0.5
    assert sorted(pooled.position_errors_m) == [0.001, 0.002, 0.003, 0.010]


def test_nothing_counted():
    counted = np.zeros((3, 1), bool)
    [s] = detection_scores(counted, ~counted, np.zeros((3, 1, 3)), np.zeros((3, 1, 3)), per_entity=False)
    assert s.detection_rate == 0.0 and np.isnan(s.median_position_error_m)
