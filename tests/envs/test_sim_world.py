"""The simulated block world: every task builds, markers project where the model says, depth and calibration
agree, per-seed determinism on this MuJoCo version, one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

from gfvla_data.errors import GfvlaError
from lerobot_env_gfvla.geometry import matrix
from lerobot_env_gfvla.sim import BlockWorld
from lerobot_env_gfvla.tasks import FAMILIES, TASKS, VARIATIONS, make_layout, parse_task


def test_every_task_and_variation_builds():
    for name in TASKS:
        for v in ("", *(f"+{x}" for x in VARIATIONS)):
            layout = make_layout(name + v, 1)
            ids = [p.block.id for p in layout.placements]
            assert len(ids) == len(set(ids))
            assert {s.block for s in layout.slots} <= set(ids)
            if v == "+distractor":
                assert layout.distractor in ids and layout.distractor not in {s.block for s in layout.slots}
    expected = {
        "shape_generalization",
        "spatial_relation",
        "absolute_pose",
        "relative_pose",
        "single_hand",
        "letters",
        "towers",
    }
    assert set(FAMILIES) == expected
    assert {
        "letter_R",
        "letter_V",
        "letter_L",
        "letter_M",
        "letters_VLM",
        "tower_square",
        "tower_asymmetric",
        "tower_triangular_base",
    } <= set(TASKS)


def test_letter_slots_do_not_overlap():
    from lerobot_env_gfvla.geometry import quat_from_rpy
    from lerobot_env_gfvla.success import footprint, polygon_gap

    for name in [n for n in TASKS if TASKS[n].family == "letters"]:
        layout = make_layout(name, 0)
        shapes = {p.block.id: p.block.shape for p in layout.placements}
        fp = [footprint(s.pos, quat_from_rpy([0, 0, s.yaw]), shapes[s.block]) for s in layout.slots]
        for i in range(len(fp)):
            for j in range(i + 1, len(fp)):
                assert polygon_gap(fp[i], fp[j]) >= 0.009, (
                    name,
                    layout.slots[i].block,
                    layout.slots[j].block,
                )


def test_polygon_gap():
    from lerobot_env_gfvla.success import polygon_gap

    sq = lambda x, y: np.array([[x - 1, y - 1], [x + 1, y - 1], [x + 1, y + 1], [x - 1, y + 1]], float)  # noqa: E731
    assert polygon_gap(sq(0, 0), sq(3, 0)) == pytest.approx(1.0)
    assert polygon_gap(sq(0, 0), sq(1.5, 0)) == pytest.approx(-0.5)
    assert polygon_gap(sq(0, 0), sq(3, 3)) == pytest.approx(np.sqrt(2))


@pytest.mark.parametrize("bad", ["letter_Q", "tower_square+upside_down", ""])
def test_unknown_task_is_one_line_error(bad):
    with pytest.raises(GfvlaError) as e:
        parse_task(bad)
    assert "\n" not in str(e.value) and "choose one of" in str(e.value) or "variations are" in str(e.value)


def test_markers_project_onto_their_corners_and_depth_matches_calibration():
    """ArUco detection on a 640x480 render finds the plates where T_world_camera, intrinsics, the entity pose
    and T_entity_marker put them (within 2 px), and depth equals the camera-frame z of a block's top face."""
    import cv2

    from lerobot_env_gfvla.rendering import SceneRenderer
    from lerobot_env_gfvla.scene import ARUCO_DICT_NAME

    layout = make_layout("tower_asymmetric+distractor", 3)
    w = BlockWorld(layout, "hands")
    w.step(100)
    r = SceneRenderer(w.model, 640, 480)
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, ARUCO_DICT_NAME)))
    by_id = {m.id: m for m in w.markers}
    assert len(by_id) == len(w.markers)
    seen = set()
    for cam in layout.cameras:
        rgb, depth = r.render(w.data, cam.name, depth=True)
        k = cam.intrinsics(640, 480)
        km = np.array([[k["fx"], 0, k["cx"]], [0, k["fy"], k["cy"]], [0, 0, 1]])
        t_cw = np.linalg.inv(cam.T_world_camera())
        corners, ids, _ = det.detectMarkers(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
        assert ids is not None and len(ids) >= 3
        for c, i in zip(corners, ids.ravel()):
            m = by_id[int(i)]
            seen.add(m.entity)
            if m.kind == "hand":
                p = w.hand_pose(m.entity.split("_")[0])
            else:
                p = w.block_pose(m.entity)
            s = m.size_m / 2
            obj = np.array(
                [[-s, s, 0, 1], [s, s, 0, 1], [s, -s, 0, 1], [-s, -s, 0, 1]]
            ).T  # ArUco corner order
            pc = (t_cw @ matrix(p.pos, p.quat) @ m.T_entity_marker @ obj)[:3]
            uv = (km @ pc)[:2] / (km @ pc)[2]
            assert np.abs(uv.T - c[0]).max() < 2.0, (cam.name, m.entity, uv.T, c[0])
        top = w.block_pose("red_cube").pos + [0, 0, 0.025]
        pc = t_cw @ np.r_[top, 1]
        u, v = (km @ pc[:3])[:2] / pc[2]
        assert depth[int(round(v)), int(round(u))] == pytest.approx(pc[2], abs=0.004)
    assert {"left_hand", "right_hand", "red_cube"} <= seen
    r.close()


def _rollout(task: str, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    from lerobot_env_gfvla.env import GfvlaBlocksEnv
    from lerobot_env_gfvla.expert import ScriptedExpert

    env = GfvlaBlocksEnv(task, obs_type="agent_pos_env_state")
    obs, _ = env.reset(seed=seed)
    ex = ScriptedExpert(env)
    ex.reset()
    states, blocks = [obs["agent_pos"]], [obs["environment_state"]]
    for _ in range(steps):
        obs, *_ = env.step(ex.act())
        states.append(obs["agent_pos"])
        blocks.append(obs["environment_state"])
    env.close()
    return np.array(states), np.array(blocks)


def test_same_seed_same_episode_on_this_mujoco():
    a = _rollout("tower_square", 4, 40)
    b = _rollout("tower_square", 4, 40)
    c = _rollout("tower_square", 5, 1)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.allclose(a[1][0], c[1][0])  # another seed, another initial layout
    assert np.ptp(a[1][:, 2]) > 0.01 or np.ptp(a[1][:, 0]) > 0.01 or np.ptp(a[0], axis=0).max() > 0.05
