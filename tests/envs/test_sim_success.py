"""Each task family's success check accepts what the scripted expert built and rejects a perturbed result;
grasp/place events and 6D pose errors come with it."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_env_gfvla.env import GfvlaBlocksEnv
from lerobot_env_gfvla.evaluate import run_expert_episode
from lerobot_env_gfvla.geometry import quat_from_rpy
from lerobot_env_gfvla.success import goal_reached

# One task per family (envs/README.md's 20-seed table covers all tasks); seeds differ to vary layouts.
CASES = [
    ("shape_prism", 0),
    ("spatial_next_to", 1),
    ("pose_6d", 2),
    ("relative_above", 3),
    ("single_hand_move", 4),
    ("letter_L", 5),
    ("tower_square", 6),
]


def _perturb(env: GfvlaBlocksEnv, how: str) -> None:
    w = env.world
    block = env.layout.slots[-1].block
    a = w._qadr[block]
    if how == "shift":
        w.data.qpos[a : a + 2] += [0.035, -0.03]  # 4.6 cm off, still on the table
        w.data.qpos[a + 2] = max(w.data.qpos[a + 2], 0.026)
    else:  # turn it by 25 deg about z (beyond 10 deg), or tip it over for yaw-free checks
        yaw = w.block_pose(block).rpy[2] + np.radians(25)
        tilt = np.radians(30) if env.layout.task.yaw_tol >= np.pi else 0.0
        w.data.qpos[a + 3 : a + 7] = quat_from_rpy([tilt, 0.0, yaw])
    w.data.qvel[:] = 0
    import mujoco

    mujoco.mj_forward(w.model, w.data)


@pytest.mark.parametrize("task,seed", CASES)
def test_checker_accepts_expert_and_rejects_perturbation(task, seed):
    env = GfvlaBlocksEnv(task, obs_type="agent_pos")
    r = run_expert_episode(env, seed)
    assert r["success"], r
    ok, res = goal_reached(env.world, env.layout)
    assert ok and all(x.ok for x in res)
    grasps = [e for e in r["events"] if e["kind"] == "grasp"]
    places = [e for e in r["events"] if e["kind"] == "place"]
    assert len(grasps) >= len(env.layout.slots) and all(e["success"] for e in grasps)
    assert len(places) == len(env.layout.slots) and all(e["success"] for e in places)
    assert all(p["pos_err_m"] < 0.02 for p in r["pose_error_6d"])
    for how in ("shift", "turn"):
        state = (env.world.data.qpos.copy(), env.world.data.qvel.copy())
        _perturb(env, how)
        ok, res = goal_reached(env.world, env.layout)
        assert not ok, (task, how, res)
        env.world.data.qpos[:], env.world.data.qvel[:] = state
    env.close()


def test_tower_must_stand_for_one_second():
    """A tower that satisfies its slots for less than hold_s is not a success yet."""
    env = GfvlaBlocksEnv("tower_square", obs_type="agent_pos")
    assert env.layout.task.hold_s == 1.0
    r = run_expert_episode(env, 7)
    assert r["success"]
    tr = env.tracker
    assert tr.held_since is not None and env.world.time - tr.t0 - tr.held_since >= 1.0 - 1e-6
    env.close()


def test_holding_a_block_is_not_success():
    env = GfvlaBlocksEnv("single_hand_move", obs_type="agent_pos")
    env.reset(seed=0)
    w = env.world
    slot = env.layout.slots[0]
    a = w._qadr[slot.block]
    w.data.qpos[a : a + 3] = slot.pos  # the block is in place ...
    import mujoco

    mujoco.mj_forward(w.model, w.data)
    assert goal_reached(w, env.layout)[0]
    w.data.qpos[a : a + 3] = [0.4, 0.3, 0.025]  # ... and elsewhere it is not
    mujoco.mj_forward(w.model, w.data)
    assert not goal_reached(w, env.layout)[0]
    env.close()


def test_success_intervals_are_wilson_95_percent():
    import pytest

    from lerobot_env_gfvla.evaluate import wilson_interval

    # published values of the Wilson score interval (z = 1.96)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson_interval(48, 50) == pytest.approx((0.8654, 0.9890), abs=1e-4)
