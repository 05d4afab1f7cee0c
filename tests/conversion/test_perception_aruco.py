"""ArUco back-end on rendered demos with known marker poses: accuracy, depth, the planar flip, marker maps."""

from __future__ import annotations

import numpy as np
import pytest

from gfvla_conversion.perception.aruco import FlipResolver
from gfvla_conversion.perception.geometry import transform
from gfvla_conversion.perception.markers import read_markers
from gfvla_conversion.perception.report import perception_report
from gfvla_conversion.perception.synthetic import default_scene, write_demo
from gfvla_conversion.readers.demos import read_demo
from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import read_tracks


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return write_demo(default_scene(num_frames=40, seed=1), tmp_path_factory.mktemp("aruco") / "demo_000000")


@pytest.fixture(scope="module")
def gt(demo):
    return read_tracks(demo / "ground_truth" / "tracks.parquet")


def test_depth_aided_poses_are_millimetre_accurate(demo, gt):
    rep = perception_report(read_demo(demo, "aruco"), gt)
    assert set(rep.entities) == {"left_hand", "right_hand", "red_cube"} and not rep.missing
    for e in rep.entities.values():
        assert e.detection_rate >= 0.95, e
        assert e.median_position_error_m < 0.002, e
        assert e.median_rotation_error_rad < np.radians(3), e


def test_depth_improves_on_pnp_range(demo, gt):
    with_depth = perception_report(read_demo(demo, "aruco"), gt)
    rgb_only = perception_report(
        read_demo(demo, "aruco", backend_options={"aruco": {"use_depth": False}}), gt
    )
    for name, e in rgb_only.entities.items():
        assert e.median_position_error_m < 0.010, e  # RGB only: still within a centimetre at ~0.5 m
        assert with_depth.entities[name].median_position_error_m < e.median_position_error_m


def test_flip_resolver_follows_the_previous_pose():
    rot = transform(np.eye(3), [0, 0, 0.5])
    flipped = transform(
        np.diag([1.0, -1.0, -1.0]) @ np.array([[1, 0, 0], [0, 0.96, -0.28], [0, 0.28, 0.96]]), [0, 0, 0.5]
    )
    fr = FlipResolver(ambiguity_ratio=2.0, memory_frames=5)
    _, ambiguous = fr.choose(7, 0, [rot, flipped], np.array([0.30, 0.31]))
    assert ambiguous  # nothing to go by on the first frame
    # Next frame the reprojection errors favour the flipped solution slightly: the previous pose wins.
    chosen, ambiguous = fr.choose(7, 1, [flipped, rot], np.array([0.29, 0.31]))
    assert chosen is rot and not ambiguous
    # A clearly better solution is taken even if it disagrees with the past.
    chosen, _ = fr.choose(7, 2, [flipped, rot], np.array([0.1, 3.0]))
    assert chosen is flipped


def test_undetected_frames_are_masked_not_invented(tmp_path):
    scene = default_scene(num_frames=20, seed=2)
    j = scene.tracks.entity_index("red_cube")
    scene.tracks.position[8:14, j] = [3.0, 3.0, 0.0]  # far outside the view: the camera cannot see it
    ep = read_demo(write_demo(scene, tmp_path / "d"), "aruco")
    valid = ep.tracks.valid[:, ep.tracks.entity_index("red_cube")]
    assert not valid[8:14].any() and valid[:8].all()
    assert ep.detection_rate["red_cube"] == pytest.approx(14 / 20)
    assert np.isnan(ep.tracks.position[8:14, ep.tracks.entity_index("red_cube")]).all()


@pytest.mark.parametrize(
    "text, fix",
    [
        ("dictionary: DICT_NOPE\nmarkers: [{id: 0, entity: a, size_m: 0.05}]", "unknown ArUco dictionary"),
        (
            "dictionary: DICT_4X4_50\nmarkers: [{id: 0, entity: a, size_m: 0.05}, {id: 0, entity: b, size_m: "
            "0.05}]",
            "appears twice",
        ),
        ("dictionary: DICT_4X4_50\nmarkers: [{id: 0, entity: a}]", "missing key 'size_m'"),
        ("dictionary: DICT_4X4_50\nmarkers: [{id: 0, entity: a, size_m: 50}]", None),
        (
            "dictionary: DICT_4X4_50\nmarkers: [{id: 0, entity: a, size_m: 0.05, T_entity_marker: [1, 2, 3]}]",
            "4x4",
        ),
    ],
)
def test_marker_map_errors_name_the_file(tmp_path, text, fix):
    p = tmp_path / "markers.yaml"
    p.write_text(text)
    if fix is None:
        assert read_markers(p).markers[0].size_m == 50  # valid YAML, odd but legal size
        return
    with pytest.raises(GfvlaError, match=fix) as err:
        read_markers(p)
    assert str(p) in str(err.value) and "\n" not in str(err.value)


def test_depth_sees_the_plane_of_small_frontal_markers(tmp_path):
    """3 cm markers 0.9 m under a top-down camera (~20 px): IPPE's two solutions both tilt, depth does not."""
    scene = default_scene(
        num_frames=30, seed=3, hand_marker_m=0.03, object_marker_m=0.03, eye=(0.0, -0.02, 0.9)
    )
    folder = write_demo(scene, tmp_path / "demo_000000")
    gt = read_tracks(folder / "ground_truth" / "tracks.parquet")
    with_depth = perception_report(read_demo(folder, "aruco"), gt)
    rgb_only = perception_report(
        read_demo(folder, "aruco", backend_options={"aruco": {"use_depth": False}}), gt
    )
    for _name, e in with_depth.entities.items():
        assert e.median_rotation_error_rad < np.radians(3), e
        assert e.median_position_error_m < 0.002, e
    worst_rgb = max(e.median_rotation_error_rad for e in rgb_only.entities.values())
    worst_depth = max(e.median_rotation_error_rad for e in with_depth.entities.values())
    assert worst_rgb > 2 * worst_depth
