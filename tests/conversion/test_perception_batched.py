"""The batched marker maths (all markers of a frame, all entities of an episode at once) gives what the
one-at-a-time definitions give: window medians of depth, depth-fitted marker poses, and the weighted pose fusion."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from gfvla_conversion.perception.aruco import _pose_from_depth
from gfvla_conversion.perception.geometry import (
    fuse_pose_groups,
    fuse_poses,
    median_depth,
    pose6,
    pose6_many,
    transform,
)
from gfvla_conversion.perception.marker_depth import depth_marker_poses, median_depths

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
DIST = np.zeros(5)


def test_median_depths_equal_the_per_pixel_median():
    rng = np.random.default_rng(3)
    raw = rng.integers(400, 900, (48, 64)).astype(np.uint16)
    raw[rng.random(raw.shape) < 0.3] = 0  # holes: no depth
    raw[8:19, 18:29] = 0  # a window with no valid value at all
    scale = 0.001
    uv = np.column_stack(
        [rng.uniform(-3, 67, 400), rng.uniform(-3, 51, 400)]
    )  # off-image and at the borders too
    uv[:5] = [
        [23, 13],
        [0, 0],
        [63, 47],
        [63.5, 12],
        [10.5, 20.5],
    ]  # empty window, corners, ties of the rounding
    radii = rng.integers(1, 4, len(uv))
    got = median_depths(raw, uv, radii, scale)
    want = np.array(
        [median_depth(raw.astype(np.float64) * scale, u, v, int(r)) for (u, v), r in zip(uv, radii)]
    )
    np.testing.assert_array_equal(got, want)
    assert np.isnan(got[0]) and np.isfinite(got[1:3]).all()


def _square(centre_px, side_px):
    cx, cy = centre_px
    h = side_px / 2
    return np.array([[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h], [cx - h, cy + h]])


def test_batched_depth_poses_equal_one_marker_at_a_time():
    size, z = 0.04, 0.5
    s = size / 2
    model = np.array([[-s, s, 0], [s, s, 0], [s, -s, 0], [-s, -s, 0]])
    raw = np.full((480, 640), int(z * 1000), dtype=np.uint16)
    raw[:, 500:] = 600  # a step under the last marker: probes off the square
    raw[290:350, 90:150] = 0  # a hole: no depth under a marker
    side_px = 600 * size / z
    centres = [(320, 240), (200, 150), (120, 320), (500, 100), (520, 400)]
    quads = np.stack([_square(c, side_px) for c in centres])
    ranges = np.array([z, z, z, z, 2 * z])  # the last disagrees with depth by 50 %: an occluder
    batched = depth_marker_poses(np.stack([model] * len(centres)), quads, ranges, raw, 0.001, K, DIST, 0.25)
    depth_m = raw.astype(np.float64) * 0.001
    single = [
        _pose_from_depth(model, q, depth_m, K, DIST, transform(np.eye(3), [0, 0, r]), 0.25)
        for q, r in zip(quads, ranges)
    ]
    assert [b is None for b in batched] == [t is None for t in single]
    assert sum(b is not None for b in batched) == 2 and batched[2] is None and batched[4] is None
    for b, t in zip(batched, single):
        if b is not None:
            np.testing.assert_allclose(b, t, atol=1e-12)
            assert abs(b[2, 3] - z) < 1e-3  # the marker's range from depth


OUTLIER_RAD = float(np.deg2rad(45))


def _fuse_one_at_a_time(poses, weights, outlier_rad=OUTLIER_RAD):
    """The fusion's definition for one entity, written out with SciPy's Rotation.mean."""
    w = np.asarray(weights, dtype=float)
    w = np.where(np.isfinite(w) & (w > 0), w, 0.0)
    best = int(np.argmax(w))
    ang = [Rotation.from_matrix(T[:3, :3].T @ poses[best][:3, :3]).magnitude() for T in poses]
    keep = [i for i, a in enumerate(ang) if a <= outlier_rad]
    wk = w[keep] + 1e-9
    t = np.average(np.stack([poses[i][:3, 3] for i in keep]), axis=0, weights=wk)
    if len(keep) == 1:
        return transform(poses[keep[0]][:3, :3], t)
    R = Rotation.from_matrix(np.stack([poses[i][:3, :3] for i in keep])).mean(weights=wk).as_matrix()
    return transform(R, t)


def test_fuse_pose_groups_equal_the_per_entity_fusion():
    rng = np.random.default_rng(7)
    poses, weights, groups, expected = [], [], [], {}
    for g in range(60):
        if g % 10 == 3:
            continue  # an entity nobody saw in that frame
        base = Rotation.from_rotvec(rng.normal(size=3) * (np.pi - 0.01 if g % 7 == 0 else 1.0))
        members = []
        for k in range(int(rng.integers(1, 6))):
            jitter = Rotation.from_rotvec(rng.normal(size=3) * 0.05)
            R = (
                (jitter * base).as_matrix()
                if k != 2
                else (Rotation.from_euler("x", np.pi) * base).as_matrix()
            )
            T = transform(R, rng.normal(size=3))
            wt = float(rng.choice([0.0, np.nan, rng.uniform(0.1, 1)])) if k else float(rng.uniform(0.5, 1))
            members.append((T, wt))
        order = rng.permutation(len(members))
        for i in order:
            poses.append(members[i][0])
            weights.append(members[i][1])
            groups.append(g)
        expected[g] = _fuse_one_at_a_time([members[i][0] for i in order], [members[i][1] for i in order])
    fused = fuse_pose_groups(np.stack(poses), np.array(weights), np.array(groups), 60)
    for g in range(60):
        if g in expected:
            np.testing.assert_allclose(fused[g], expected[g], atol=1e-9)
        else:
            assert np.isnan(fused[g]).all()
    one = [i for i, g in enumerate(groups) if g == 0]
    np.testing.assert_allclose(
        fuse_poses([poses[i] for i in one], [weights[i] for i in one]), expected[0], atol=1e-9
    )
    pos, rpy = pose6_many(fused[list(expected)])
    for k, g in enumerate(expected):
        p, r = pose6(expected[g])
        np.testing.assert_allclose(pos[k], p, atol=1e-9)
        np.testing.assert_allclose(
            Rotation.from_euler("xyz", rpy[k]).as_matrix(),
            Rotation.from_euler("xyz", r).as_matrix(),
            atol=1e-9,
        )
