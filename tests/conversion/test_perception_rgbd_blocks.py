"""The rgbd_blocks back-end on ray-cast RGB-D frames of known boxes: poses against the exact truth, its one-line
errors (no table plane, a colour never seen, two objects of one colour), and masking under occlusion."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import one_line_error

from gfvla_conversion.common.episode import CameraCalibration
from gfvla_conversion.perception import create_backend
from gfvla_conversion.perception.base import PerceptionInput
from gfvla_conversion.perception.block_pose import fold_yaw
from gfvla_conversion.perception.objects import read_objects
from gfvla_data.errors import GfvlaError

W, H, F = 320, 240, 300.0
TABLE_RGB = (158, 148, 133)
SKIN = (222, 179, 148)
RED, BLUE, GREEN = (217, 31, 26), (31, 77, 217), (26, 166, 51)


def top_camera(height: float = 0.8) -> CameraCalibration:
    """A camera `height` above the table at the world origin, looking straight down (image x = world x)."""
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    T[:3, 3] = (0.0, 0.0, height)
    return CameraCalibration(W, H, F, F, (W - 1) / 2, (H - 1) / 2, T_world_camera=T, depth_scale_m=0.001)


def oblique_camera() -> CameraCalibration:
    """A camera 0.6 m in front of the scene and 0.45 m up, looking at the origin (about 37 degrees down)."""
    pos = np.array([0.0, -0.6, 0.45])
    z = -pos / np.linalg.norm(pos)
    x = np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, pos
    return CameraCalibration(W, H, F, F, (W - 1) / 2, (H - 1) / 2, T_world_camera=T, depth_scale_m=0.001)


def render(calib: CameraCalibration, boxes: list[tuple]) -> tuple[np.ndarray, np.ndarray]:
    """RGB and 16-bit depth (mm) of the table (z = 0) and `boxes` = (centre, size, yaw, rgb), ray-cast per pixel;
    faces are shaded by their normal so brightness varies as under real light."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays_c = np.stack([(u - calib.cx) / calib.fx, (v - calib.cy) / calib.fy, np.ones_like(u)], axis=-1)
    R, C = calib.T_world_camera[:3, :3], calib.T_world_camera[:3, 3]
    d = rays_c @ R.T  # world directions, camera-z = 1
    t_best = np.where(d[..., 2] < 0, -C[2] / np.minimum(d[..., 2], -1e-9), np.inf)
    rgb = np.empty((H, W, 3)) + TABLE_RGB
    for centre, size, yaw, colour in boxes:
        c, s = np.cos(yaw), np.sin(yaw)
        Rb = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        o = (C - np.asarray(centre)) @ Rb  # camera centre and rays in the box frame
        db = d @ Rb
        half = np.asarray(size) / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-half - o) / db, (half - o) / db
        t_near = np.nanmax(np.minimum(t1, t2), axis=-1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
        hit = (t_near <= t_far) & (t_near > 0) & (t_near < t_best)
        axis = np.argmax(np.minimum(t1, t2), axis=-1)
        shade = np.where(axis == 2, 1.0, 0.7)[..., None]
        rgb = np.where(hit[..., None], shade * np.asarray(colour, float), rgb)
        t_best = np.where(hit, t_near, t_best)
    depth = np.nan_to_num(t_best * 1000.0, nan=0.0, posinf=0.0)  # t along camera-z = 1 rays is the depth
    return np.clip(rgb, 0, 255).astype(np.uint8), np.round(depth).astype(np.uint16)


def write_objects(folder, objects: list[dict]) -> None:
    (folder / "objects.yaml").write_text(yaml.safe_dump({"objects": objects}))


CUBE = {
    "entity": "red_cube",
    "label": "cube",
    "color": list(RED),
    "size_m": [0.05, 0.05, 0.05],
    "symmetry": 4,
}
CUBOID = {
    "entity": "blue_cuboid",
    "label": "cuboid",
    "color": list(BLUE),
    "size_m": [0.1, 0.05, 0.05],
    "symmetry": 2,
}


def detect(folder, frames: dict[str, list[tuple[np.ndarray, np.ndarray]]], calibs: dict):
    inp = PerceptionInput(
        folder,
        30.0,
        len(next(iter(frames.values()))),
        {cam: [f[0] for f in fr] for cam, fr in frames.items()},
        {cam: [f[1] for f in fr] for cam, fr in frames.items()},
        calibs,
    )
    return create_backend("rgbd_blocks").detect(inp)


def test_poses_of_resting_blocks_match_the_truth(tmp_path):
    write_objects(tmp_path, [CUBE, CUBOID])
    truth = {"red_cube": ((0.06, 0.03, 0.025), 0.3), "blue_cuboid": ((-0.08, -0.05, 0.025), -0.5)}
    boxes = [
        (truth["red_cube"][0], (0.05,) * 3, 0.3, RED),
        (truth["blue_cuboid"][0], (0.1, 0.05, 0.05), -0.5, BLUE),
    ]
    calibs = {"top": top_camera(), "oblique": oblique_camera()}
    frames = {cam: [render(c, boxes)] * 3 for cam, c in calibs.items()}
    det = detect(tmp_path, frames, calibs)
    tracks = det.tracks
    assert tracks.names == ["red_cube", "blue_cuboid"]
    assert tracks.valid.all()
    for j, name in enumerate(tracks.names):
        pos, yaw = truth[name]
        sym = 4 if name == "red_cube" else 2
        assert np.linalg.norm(tracks.position[0, j] - pos) < 0.005, name
        assert abs(fold_yaw(tracks.orientation[0, j, 2] - yaw, sym)) < np.radians(3), name


def test_a_block_covered_by_a_hand_is_masked_not_invented(tmp_path):
    """A skin-coloured slab over the cube: those frames are masked; where it covers the half of the
    cuboid nearer the camera, the cuboid is masked too, not placed from its far half (completing it away from
    the camera would put it 5 cm off)."""
    write_objects(tmp_path, [CUBE, CUBOID])
    cube = ((0.06, 0.03, 0.025), (0.05,) * 3, 0.0, RED)
    cuboid = ((-0.08, -0.05, 0.025), (0.1, 0.05, 0.05), 0.0, BLUE)
    over_cube = ((0.06, 0.03, 0.07), (0.07, 0.07, 0.02), 0.0, SKIN)
    over_half_cuboid = ((-0.05, -0.05, 0.07), (0.06, 0.08, 0.02), 0.0, SKIN)  # its half nearer the camera
    calib = top_camera()
    covered = [cube, cuboid, over_cube, over_half_cuboid]
    # Covered first: no earlier pose to gate against, so only the occlusion rules can mask them.
    scenes = [covered, covered, [cube, cuboid], [cube, cuboid], covered]
    det = detect(tmp_path, {"top": [render(calib, s) for s in scenes]}, {"top": calib})
    valid = det.tracks.valid
    assert valid[:, 0].tolist() == [False, False, True, True, False]
    assert valid[:, 1].tolist() == [False, False, True, True, False]
    assert (det.tracks.confidence[~valid] == 0).all()
    assert np.linalg.norm(det.tracks.position[2, 0] - cube[0]) < 0.005
    assert np.linalg.norm(det.tracks.position[2, 1] - cuboid[0]) < 0.005


def test_a_block_whose_top_is_hidden_is_placed_from_its_front_face(tmp_path):
    """The oblique camera sees only the front face of a cube held under a palm: the known size puts its centre
    half a block behind that face."""
    write_objects(tmp_path, [CUBE])
    cube = ((0.0, 0.05, 0.1), (0.05,) * 3, 0.0, RED)
    palm = ((0.0, 0.05, 0.14), (0.056, 0.06, 0.03), 0.0, SKIN)
    calib = oblique_camera()
    det = detect(tmp_path, {"oblique": [render(calib, [cube, palm])]}, {"oblique": calib})
    assert det.tracks.valid[0, 0]
    assert np.linalg.norm(det.tracks.position[0, 0] - cube[0]) < 0.008


def test_a_turned_block_whose_top_is_hidden_is_placed_from_its_two_side_faces(tmp_path):
    """Turned 30 degrees under a palm, the cube shows the oblique camera two side faces and no top: an L whose
    minimum-area rectangle lies across its diagonal (longer than the cube); the rectangle along its sides places
    it and gives its yaw."""
    write_objects(tmp_path, [CUBE])
    yaw = np.radians(30.0)
    cube = ((0.0, 0.05, 0.1), (0.05,) * 3, yaw, RED)
    palm = ((0.0, 0.05, 0.14), (0.056, 0.056, 0.03), yaw, SKIN)
    calib = oblique_camera()
    det = detect(tmp_path, {"oblique": [render(calib, [cube, palm])]}, {"oblique": calib})
    assert det.tracks.valid[0, 0]
    assert np.linalg.norm(det.tracks.position[0, 0] - cube[0]) < 0.008
    assert abs(fold_yaw(det.tracks.orientation[0, 0, 2] - yaw, 4)) < np.radians(3)


def test_no_table_plane_is_one_line(tmp_path):
    write_objects(tmp_path, [CUBE])
    calib = top_camera()
    rgb, _ = render(calib, [])
    rng = np.random.default_rng(0)
    clutter = rng.integers(300, 1500, size=(H, W)).astype(np.uint16)  # no plane holds 30 % of these points
    one_line_error(
        GfvlaError,
        lambda: detect(tmp_path, {"top": [(rgb, clutter)]}, {"top": calib}),
        "cameras/top/depth",
        "no table plane found",
    )


def test_a_colour_never_seen_is_one_line(tmp_path):
    write_objects(tmp_path, [CUBE, {**CUBOID, "entity": "green_cuboid", "color": list(GREEN)}])
    calib = top_camera()
    scene = [
        ((0.06, 0.03, 0.025), (0.05,) * 3, 0.0, RED),
        ((-0.08, -0.05, 0.025), (0.1, 0.05, 0.05), 0.0, BLUE),
    ]
    one_line_error(
        GfvlaError,
        lambda: detect(tmp_path, {"top": [render(calib, scene)]}, {"top": calib}),
        "objects.yaml",
        "green_cuboid",
        "#1aa633",
        "never seen",
    )


def test_two_objects_of_one_colour_is_one_line(tmp_path):
    write_objects(tmp_path, [CUBE, {**CUBOID, "color": [200, 30, 25]}])
    one_line_error(
        GfvlaError, lambda: read_objects(tmp_path / "objects.yaml"), "red_cube", "blue_cuboid", "one colour"
    )


@pytest.mark.parametrize(
    "entry, needle",
    [
        ({"entity": "a", "color": [1, 2, 3]}, "missing key 'size_m'"),
        ({"entity": "a", "color": "red", "size_m": [0.05, 0.05, 0.05]}, "color 'red'"),
        ({"entity": "a", "color": [1, 2, 3], "size_m": [0.05, 0.05]}, "size_m"),
        ({"entity": "a", "color": [1, 2, 3], "size_m": [0.05] * 3, "symmetry": 3}, "symmetry 3"),
    ],
)
def test_object_list_errors_are_one_line(tmp_path, entry, needle):
    write_objects(tmp_path, [entry])
    one_line_error(GfvlaError, lambda: read_objects(tmp_path / "objects.yaml"), "objects.yaml", needle)


def test_no_object_list_is_one_line(tmp_path):
    one_line_error(
        GfvlaError, lambda: create_backend("rgbd_blocks").entities(tmp_path), "objects.yaml", "no object list"
    )


def test_joins_a_hand_back_end(tmp_path):
    """Objects from rgbd_blocks, hands from the palm markers of markers.yaml."""
    write_objects(tmp_path, [CUBE, CUBOID])
    hand = {"entity": "left_hand", "kind": "hand", "label": "hand", "size_m": 0.036}
    doc = {
        "dictionary": "DICT_4X4_100",
        "markers": [{"id": 0, **hand}, {"id": 1, **hand, "entity": "right_hand"}],
    }
    (tmp_path / "markers.yaml").write_text(yaml.safe_dump(doc))
    ents = create_backend("rgbd_blocks+aruco").entities(tmp_path)
    assert [(e.name, e.kind) for e in ents] == [
        ("red_cube", "object"),
        ("blue_cuboid", "object"),
        ("left_hand", "hand"),
        ("right_hand", "hand"),
    ]


def test_colour_features_match_their_definition():
    """The channel-by-channel computation equals the definition's reductions over the colour axis, for the
    frames' uint8 and the object list's float colours."""
    from gfvla_conversion.perception.objects import colour_features

    rng = np.random.default_rng(0)
    for rgb in (rng.integers(0, 256, (500, 3), dtype=np.uint8), rng.uniform(0, 255, (50, 3))):
        x = rgb.astype(np.float32) if rgb.dtype == np.uint8 else rgb
        low, high = x.min(axis=-1, keepdims=True), x.max(axis=-1, keepdims=True)
        hue = (x - low) / np.maximum((x - low).sum(axis=-1, keepdims=True), 1e-6)
        got_hue, got_sat = colour_features(rgb)
        np.testing.assert_array_equal(got_hue, hue)
        np.testing.assert_array_equal(got_sat, ((high - low) / np.maximum(high, 1e-6))[..., 0])
    assert colour_features(np.zeros(3, np.uint8))[1] == 0.0  # black: no saturation, no NaN


@pytest.mark.parametrize("saturation, matched", [(0.25, True), (0.24, False)])
def test_a_pixel_at_the_saturation_bound_is_judged_by_the_bound(tmp_path, saturation, matched):
    """Pixels too grey to match are dropped before their hue is computed; the bound itself stays the exact
    test: a block seen with exactly the least saturation is found, one seen just below it is not (the hue is
    the listed colour's in both)."""
    high = 200
    colour = (high, round(high * (1 - saturation)), round(high * (1 - saturation)))
    write_objects(tmp_path, [dict(CUBE, color=[200, 150, 150])])  # saturation 0.25, the least listed
    calib = top_camera()
    rgb, depth = render(calib, [((0.0, 0.0, 0.025), (0.05,) * 3, 0.0, colour)])
    be = create_backend("rgbd_blocks")
    objects = read_objects(tmp_path / "objects.yaml")
    geom = be.camera_geometry(tmp_path, "top", calib, depth)
    hue = np.stack([o.hue for o in objects.objects]).astype(np.float32)
    sat = np.array([o.saturation for o in objects.objects], np.float32)
    regions = be.colour_regions(rgb, depth, calib.depth_scale_m, geom, hue, sat)
    assert (0 in regions.parts) is matched
