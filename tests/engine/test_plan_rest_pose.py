"""A placement's pose is where the block comes to rest, also when the camera loses its marker under the hand
while it is set down (ArUco from above): the planner takes the first observation after the release, not the
last one before it."""

from __future__ import annotations

import dataclasses

import numpy as np

from gfvla_data.pipeline import analyze
from gfvla_reproduce.synthetic import make_demo


def _place_pose(plan, obj):
    for s in plan.steps:
        for side in ("left", "right"):
            v = s.param.get(side)
            if s.node == "PlaceObjDual" and v is not None and v["object"] == obj:
                return np.array(v["pose"])
    raise AssertionError(f"no placement of {obj}")


def test_placement_pose_is_the_first_sighting_after_a_covered_release():
    demo = make_demo("pick_place", seed=0)
    clean = analyze(demo.tracks)
    sub = clean.segmentation.subtasks[0]
    tr = demo.tracks
    j = tr.names.index(sub.object)
    release = sub.end_frame - 1
    # The block is hidden from where it is still 3 cm or more from its resting place (the synthetic blocks
    # slide on the table) until 10 frames after the release.
    off = np.linalg.norm(tr.position[:, j] - tr.position[release, j], axis=1)
    hidden_from = int(np.flatnonzero((np.arange(len(off)) < release) & (off > 0.03))[-1]) + 1
    valid = tr.valid.copy()
    position = tr.position.copy()
    valid[hidden_from : release + 10, j] = False
    position[hidden_from : release + 10, j] = np.nan
    covered = dataclasses.replace(tr, valid=valid, position=position)

    got = analyze(covered)
    assert [(s.object, s.hand) for s in got.segmentation.subtasks] == [
        (s.object, s.hand) for s in clean.segmentation.subtasks
    ]
    want = _place_pose(clean.plan, sub.object)
    pose = _place_pose(got.plan, sub.object)
    assert np.linalg.norm(pose[:3] - want[:3]) < 0.002  # where it rests, not where it was last seen moving
    assert np.linalg.norm(tr.position[hidden_from - 1, j] - want[:3]) > 0.03  # what the last sighting says
