"""conversion/gfvla_conversion/readers/alignment.py: the grid, the coverage rule and each method, numerically."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gfvla_conversion.readers import alignment


def test_grid_is_frame_index_over_fps():
    g = alignment.frame_grid(1.0, 30.0)
    assert len(g) == 31
    assert np.array_equal(g, np.arange(31) / 30.0)
    assert len(alignment.frame_grid(1.0 - 1e-9, 30.0)) == 31  # float noise at the end keeps the last frame
    assert len(alignment.frame_grid(0.98, 30.0)) == 30


def test_linear_recovers_a_linear_motion_from_jittered_samples():
    rng = np.random.default_rng(1)
    ts = 0.013 + np.arange(200) / 100 + rng.uniform(-0.002, 0.002, 200)
    vals = np.stack([0.1 + 0.2 * ts, -3.0 * ts], axis=1)
    grid = alignment.frame_grid(1.5, 30) + 0.02
    a = alignment.linear(ts, vals, grid, max_gap_s=0.05)
    assert a.ok.all()
    np.testing.assert_allclose(a.values[:, 0], 0.1 + 0.2 * grid, atol=1e-12)
    np.testing.assert_allclose(a.values[:, 1], -3.0 * grid, atol=1e-12)
    assert 0 < a.worst_dt_s <= 0.0075


def test_nearest_picks_the_closest_sample():
    ts = np.array([0.0, 0.031, 0.070, 0.101, 0.129])
    grid = np.array([0.0, 1 / 30, 2 / 30, 3 / 30, 4 / 30])
    a = alignment.nearest(ts, grid, max_gap_s=0.1)
    assert a.values.tolist() == [0, 1, 2, 3, 4]
    a = alignment.nearest(ts, np.array([0.05, 0.051, 0.115, 0.116]), max_gap_s=0.1)
    assert a.values.tolist() == [1, 2, 3, 4]
    assert a.worst_dt_s == pytest.approx(0.019)


def test_slerp_of_a_known_rotation():
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    ts = np.array([0.0, 1.0])
    rots = Rotation.from_rotvec([np.zeros(3), axis * 1.2])
    a = alignment.slerp(ts, rots.as_quat(), np.array([0.25, 0.5, 1.0]), max_gap_s=2.0)
    got = Rotation.from_quat(a.values).as_rotvec()
    np.testing.assert_allclose(got, np.outer([0.3, 0.6, 1.2], axis), atol=1e-12)
    # Shortest path: q and -q are the same rotation, slerp must not swing the long way round.
    q1 = Rotation.from_rotvec([0, 0, 0.4]).as_quat()
    a = alignment.slerp(ts, np.stack([[0, 0, 0, 1.0], -q1]), np.array([0.5]), max_gap_s=2.0)
    assert alignment.quat_to_rpy(a.values)[0, 2] == pytest.approx(0.2)


def test_quat_to_rpy_matches_the_tracks_convention():
    rpy = np.array([[0.1, -0.2, 0.3], [0.0, 0.0, -2.5]])
    q = Rotation.from_euler("xyz", rpy).as_quat()
    np.testing.assert_allclose(alignment.quat_to_rpy(q), rpy, atol=1e-12)


def test_hold_keeps_the_last_command():
    ts = np.array([0.0, 0.2, 0.4])
    vals = np.array([[1.0], [2.0], [3.0]])
    a = alignment.hold(ts, vals, np.array([-0.05, 0.0, 0.19, 0.2, 0.39, 0.5]), max_gap_s=0.25)
    assert a.values[:, 0].tolist() == [1.0, 1.0, 1.0, 2.0, 2.0, 3.0]
    assert a.ok.all()
    assert a.worst_dt_s == pytest.approx(0.19)


def test_coverage_rule_inside_and_at_the_edges():
    ts = np.array([0.0, 0.1, 0.5, 0.6])
    grid = np.array([-0.2, -0.05, 0.05, 0.3, 0.55, 0.65, 0.75])
    for fn in (alignment.nearest, alignment.hold):
        a = fn(ts, grid, 0.1) if fn is alignment.nearest else fn(ts, ts[:, None], grid, 0.1)
        assert a.ok.tolist() == [False, True, True, False, True, True, False]
    a = alignment.linear(ts, ts[:, None], grid, 0.1)
    assert a.ok.tolist() == [False, True, True, False, True, True, False]
    assert a.values[0, 0] == 0.0 and a.values[-1, 0] == 0.6  # held at the edges, flagged by ok


def test_empty_stream_covers_nothing():
    a = alignment.linear(np.zeros(0), np.zeros((0, 3)), np.arange(3) / 30, 0.1)
    assert not a.ok.any() and a.values.shape == (3, 3)
