"""The input guard on normalization statistics: a floor on each component's scale, nothing else changed."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gfvla_dataset.stats_guard import DEFAULT_FLOOR, guard_stats, tiny_spread

FEATURES = {"observation.state": {"names": ["x", "roll", "gripper"]}}


def stats(std=(0.2, 1.3e-4, 0.0)):
    return {
        "observation.state": {
            "mean": np.array([0.1, 0.0, 0.5]),
            "std": np.array(std),
            "min": np.array([-0.3, -2e-4, 0.5]),
            "max": np.array([0.4, 3e-4, 0.5]),
            "q01": np.array([-0.2, -1e-4, 0.5]),
            "q99": np.array([0.3, 1e-4, 0.5]),
        },
        "action": {"mean": np.zeros(3), "std": np.array([1e-5, 1e-5, 1e-5])},
    }


def test_tiny_scales_are_raised_to_the_floor_and_every_other_value_is_kept():
    before = stats()
    after, raised = guard_stats(before, features=FEATURES)
    s = after["observation.state"]
    np.testing.assert_array_equal(s["std"], [0.2, DEFAULT_FLOOR, DEFAULT_FLOOR])
    np.testing.assert_array_equal(s["mean"], before["observation.state"]["mean"])
    # ranges: the spread component untouched, narrow ones widened around their middle to 2 x floor
    assert s["min"][0] == -0.3 and s["max"][0] == 0.4
    assert s["max"][1] - s["min"][1] == pytest.approx(2 * DEFAULT_FLOOR)
    assert (s["max"][1] + s["min"][1]) / 2 == pytest.approx(0.5e-4)
    assert s["q99"][2] - s["q01"][2] == pytest.approx(2 * DEFAULT_FLOOR)
    # features outside the guarded keys (here the action) stay LeRobot's
    np.testing.assert_array_equal(after["action"]["std"], before["action"]["std"])
    assert [(c.feature, c.index, c.name) for c in raised] == [
        ("observation.state", 1, "roll"),
        ("observation.state", 2, "gripper"),
    ]
    # the input is not modified in place
    assert before["observation.state"]["std"][1] == 1.3e-4


def test_containers_and_dtypes_are_kept():
    t = {"observation.state": {"mean": torch.zeros(2), "std": torch.tensor([1e-4, 1.0], dtype=torch.float32)}}
    out, _ = guard_stats(t)
    assert isinstance(out["observation.state"]["std"], torch.Tensor)
    assert out["observation.state"]["std"].dtype == torch.float32
    assert out["observation.state"]["std"].tolist() == pytest.approx([DEFAULT_FLOOR, 1.0])
    lists = {"observation.state": {"mean": [0.0, 0.0], "std": [1e-4, 1.0]}}
    out, _ = guard_stats(lists)
    assert out["observation.state"]["std"] == pytest.approx([DEFAULT_FLOOR, 1.0])


def test_normalized_inputs_are_bounded_for_a_resolution_step():
    before = stats()
    after, _ = guard_stats(before)
    step = np.array([1e-3, 1e-3, 1e-3])  # 1 mm / 1 mrad / 0.1 % of the gripper's travel
    raw = step / (before["observation.state"]["std"] + 1e-8)  # LeRobot's MEAN_STD
    guarded = step / (after["observation.state"]["std"] + 1e-8)
    assert raw.max() > 7  # what a policy sees today
    assert guarded.max() <= 0.1 + 1e-9


def test_tiny_spread_names_the_components_below_the_resolution():
    found = tiny_spread(stats(), FEATURES)
    assert [(c.name, c.std) for c in found] == [("roll", 1.3e-4), ("gripper", 0.0)]
    assert tiny_spread(stats(std=(0.2, 0.1, 0.1)), FEATURES) == []


def test_a_floor_that_is_not_positive_is_refused():
    with pytest.raises(ValueError, match="floor"):
        guard_stats(stats(), floor=0.0)
