"""Numerical corner cases of marker poses never cost an episode: degenerate marker views, near-singular depth
planes, rotations near +-pi, and NaN reprojection errors (which once made fuse_poses raise LinAlgError and
drop a whole letter_R demo)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gfvla_conversion.perception.aruco import _pose_from_depth, marker_confidence, marker_solutions
from gfvla_conversion.perception.geometry import fuse_poses, pose6, transform

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
DIST = np.zeros(5)
S = 0.02
OBJ = np.array([[-S, S, 0], [S, S, 0], [S, -S, 0], [-S, -S, 0]], dtype=np.float64)


def _rigid(T: np.ndarray) -> bool:
    R = T[:3, :3]
    return bool(
        np.all(np.isfinite(T))
        and np.allclose(R @ R.T, np.eye(3), atol=1e-6)
        and abs(np.linalg.det(R) - 1) < 1e-6
    )


def _corner_family(rng: np.random.Generator):
    """Corner sets from ordinary to degenerate: collinear, repeated, edge-on, sub-pixel, huge, jittered."""
    yield np.array([[100, 100], [140, 102], [141, 139], [99, 141.0]])
    yield np.array([[100, 100], [110, 100], [120, 100], [130, 100.0]])
    yield np.full((4, 2), 100.0)
    yield np.array([[100, 100], [140, 100.5], [140, 101], [100, 100.5]])
    yield np.array([[100, 100], [100.3, 100], [100.3, 100.3], [100, 100.3]])
    yield np.array([[-5000, -5000], [5000, -5000], [5000, 5000], [-5000, 5000.0]])
    for _ in range(200):
        c = np.array([[300, 200], [340, 200], [340, 240], [300, 240.0]])
        scale = rng.choice([1e-3, 0.1, 1.0, 5.0])
        yield (
            c
            + rng.normal(0, 1, c.shape) * scale
            + rng.normal(0, 1) * np.array([[1, 0], [1, 0], [1, 0], [1, 0]]) * 20
        )


def test_marker_solutions_are_finite_for_every_corner_set():
    rng = np.random.default_rng(0)
    for corners in _corner_family(rng):
        sols, errs = marker_solutions(OBJ, corners, K, DIST)
        assert len(sols) == len(errs)
        assert np.all(np.isfinite(errs)) and np.all(errs >= 0)
        for T in sols:
            assert _rigid(T) and T[2, 3] > 0


def test_the_letter_r_view_a_near_frontal_marker_whose_second_solution_is_nan():
    """The 640x480 letter_R demo's frame: IPPE returns a NaN rotation and a NaN error for the second solution."""
    import cv2

    f = 614.9999999999998  # as the recording's calibration.json gives it (the NaN needs this exact value)
    k = np.array([[f, 0, 319.5], [0, f, 239.5], [0, 0, 1]])
    s = 0.01575
    obj = np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]], dtype=np.float64)
    corners = np.array([[301.0, 52.0], [302.0, 71.0], [283.0, 72.0], [282.0, 53.0]])
    n, rvecs, _, errs = cv2.solvePnPGeneric(obj, corners, k, DIST, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    raw = np.asarray(errs, dtype=float).reshape(-1)[:n]
    assert n == 2 and np.isnan(raw).any() and np.isnan(raw.min())  # the case: the old confidence was NaN
    sols, ours = marker_solutions(obj, corners, k, DIST)
    assert len(sols) == 1 and np.isfinite(ours).all() and _rigid(sols[0])
    conf = marker_confidence(19.0, float(ours.min()), ambiguous=False)
    assert 0 < conf <= 1


def test_marker_errors_match_opencvs_definition_on_ordinary_views():
    import cv2

    corners = np.array([[100, 100], [140, 102], [141, 139], [99, 141.0]])
    n, _, _, errs = cv2.solvePnPGeneric(OBJ, corners, K, DIST, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    _, ours = marker_solutions(OBJ, corners, K, DIST)
    np.testing.assert_allclose(ours, np.asarray(errs).reshape(-1)[:n], rtol=1e-9)


@pytest.mark.parametrize("side,err", [(np.nan, 0.1), (20.0, np.nan), (20.0, np.inf), (-3.0, 0.1), (0.0, 0.0)])
def test_confidence_is_finite_for_any_input(side, err):
    c = marker_confidence(side, err, ambiguous=False)
    assert np.isfinite(c) and 0.0 <= c <= 1.0


def test_fuse_poses_with_a_nan_confidence_keeps_the_pose():
    # the letter_R case: one depth-aided estimate whose confidence came out NaN
    T = transform(Rotation.from_euler("z", -1.518).as_matrix(), [-0.040, 0.200, 0.025])
    fused = fuse_poses([T], [float("nan")])
    np.testing.assert_allclose(fused, T, atol=1e-12)
    two = fuse_poses([T, T @ transform(np.eye(3), [0.002, 0, 0])], [float("nan"), 0.5])
    assert _rigid(two)


def test_fuse_poses_ignores_non_finite_estimates():
    T = transform(np.eye(3), [0.1, 0.2, 0.3])
    bad = np.full((4, 4), np.nan)
    np.testing.assert_allclose(fuse_poses([bad, T], [0.9, 0.1]), T, atol=1e-9)
    with pytest.raises(ValueError, match="no finite"):
        fuse_poses([bad], [1.0])


@pytest.mark.parametrize("yaw", [np.pi - 1e-3, np.pi, -np.pi + 1e-4])
def test_fuse_poses_near_pi(yaw):
    # rotations either side of +-pi (quaternions of opposite sign) average to a rotation near pi, not near 0
    Ra = Rotation.from_euler("z", yaw).as_matrix()
    Rb = Rotation.from_euler("z", -yaw + (2e-3 if yaw > 0 else -2e-3)).as_matrix()
    fused = fuse_poses([transform(Ra, [0, 0, 0]), transform(Rb, [0, 0, 0])], [1.0, 1.0])
    assert _rigid(fused)
    _, rpy = pose6(fused)
    assert abs(abs(rpy[2]) - np.pi) < 5e-3


def test_depth_pose_on_near_singular_planes_is_rigid_or_none():
    corners = np.array([[300, 200], [340, 200], [340, 240], [300, 240.0]])
    T_pnp = transform(np.eye(3), [0, 0, 0.5])
    rng = np.random.default_rng(1)
    h, w = 480, 640
    cases = [np.full((h, w), 0.5)]  # a flat plane facing the camera
    ramp = np.tile(np.linspace(0.2, 0.8, w), (h, 1))
    cases.append(ramp)  # steep in x
    cases.append(
        np.where(np.arange(w)[None, :] < 320, 0.5, 0.55) * np.ones((h, 1))
    )  # a step under the marker
    cases.append(0.5 + rng.normal(0, 1e-6, (h, w)))  # numerically flat
    spike = np.full((h, w), 0.5)
    spike[205:235, 305:335] = 0.5 + 1e-12  # points almost identical in depth
    cases.append(spike)
    for depth in cases:
        T = _pose_from_depth(OBJ, corners, depth, K, DIST, T_pnp, 0.25)
        assert T is None or _rigid(T)
