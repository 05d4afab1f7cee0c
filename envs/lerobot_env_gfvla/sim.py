"""The running world: model + data for one layout, with the handles that demonstrators, experts and the env
use. Knows nothing about tasks' success or recording formats."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from lerobot_env_gfvla.geometry import quat_from_rpy, rpy_from_quat
from lerobot_env_gfvla.scene import ARMS, FINGER_MAX, FINGER_MIN, WorldSpec, build_model
from lerobot_env_gfvla.tasks import Layout

HAND_CLEARANCE = 0.013  # palm centre above a carried block's top face


@dataclass
class Pose:
    pos: np.ndarray
    quat: np.ndarray  # w x y z

    @property
    def rpy(self) -> np.ndarray:
        return rpy_from_quat(self.quat)


class BlockWorld:
    def __init__(self, layout: Layout, agents: str, shadowsize: int = 256):
        self.layout = layout
        self.agents = agents
        self.spec = WorldSpec(
            layout.placements,
            agents,
            cameras=layout.cameras,
            shadowsize=shadowsize,
            block_markers=layout.block_markers,
        )
        self.model, self.markers = build_model(self.spec)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.block_ids = [p.block.id for p in layout.placements]
        self.block_shape = {p.block.id: p.block.shape for p in layout.placements}
        self._body = {n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in self.block_ids}
        self._qadr = {
            n: m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{n}_free")]
            for n in self.block_ids
        }
        self._block_geom = {
            n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_geom") for n in self.block_ids
        }
        self._geom_block = {g: n for n, g in self._block_geom.items()}
        self.table_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table")
        if agents == "hands":
            self._mocap = {
                a: m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{a}_hand")] for a in ARMS
            }
            self._carry = {
                (a, b): mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"carry_{a}_{b}")
                for a in ARMS
                for b in self.block_ids
            }
            self._hand_body = {a: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{a}_hand") for a in ARMS}
            self.carried: dict[str, str | None] = {a: None for a in ARMS}
        else:
            self._mocap = {
                a: m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{a}_target")] for a in ARMS
            }
            self._tcp = {a: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{a}_tcp") for a in ARMS}
            self._fingers = {
                a: [i for i in range(m.nu) if m.actuator(i).name.startswith(f"{a}_finger")] for a in ARMS
            }
            self._finger_qadr = {
                a: [m.jnt_qposadr[m.actuator_trnid[i, 0]] for i in self._fingers[a]] for a in ARMS
            }
            self._gripper_bodies = {
                a: self._subtree(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{a}_gripper")) for a in ARMS
            }
            for a in ARMS:
                self.set_gripper(a, 1.0)
        mujoco.mj_forward(m, self.data)

    # ------------------------------------------------------------------ common
    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    def step(self, n: int = 1) -> None:
        mujoco.mj_step(self.model, self.data, nstep=n)

    def block_pose(self, block: str) -> Pose:
        q = self.data.qpos[self._qadr[block] : self._qadr[block] + 7]
        return Pose(q[:3].copy(), q[3:7].copy())

    def block_speed(self, block: str) -> float:
        b = self._body[block]
        return float(np.linalg.norm(self.data.cvel[b][3:]))

    def contacts(self, block: str) -> set[str]:
        """Names of what touches the block: other block ids, 'table', '<arm>_gripper'."""
        g = self._block_geom[block]
        n = self.data.ncon
        out = set()
        if n == 0:
            return out
        g1, g2 = self.data.contact.geom1[:n], self.data.contact.geom2[:n]
        others = np.concatenate([g2[g1 == g], g1[g2 == g]])
        for other in set(others.tolist()):
            if other in self._geom_block:
                out.add(self._geom_block[other])
            elif other == self.table_geom:
                out.add("table")
            elif self.agents == "grippers":
                body = self.model.geom_bodyid[other]
                for a in ARMS:
                    if body in self._gripper_bodies[a]:
                        out.add(f"{a}_gripper")
        return out

    def _subtree(self, root: int) -> set[int]:
        out = {root}
        for b in range(self.model.nbody):
            p = b
            while p > 0:
                if p == root:
                    out.add(b)
                    break
                p = self.model.body_parentid[p]
        return out

    # ------------------------------------------------------------------ hands (demonstrations)
    def hand_pose(self, arm: str) -> Pose:
        k = self._mocap[arm]
        return Pose(self.data.mocap_pos[k].copy(), self.data.mocap_quat[k].copy())

    def set_hand(self, arm: str, pos, rpy=None, quat=None) -> None:
        k = self._mocap[arm]
        self.data.mocap_pos[k] = pos
        self.data.mocap_quat[k] = quat if quat is not None else quat_from_rpy(rpy)

    def attach(self, arm: str, block: str) -> None:
        """Switch on the carry weld at the current relative pose (the hand holds the block where it touched it)."""
        eq = self._carry[(arm, block)]
        mujoco.mj_forward(self.model, self.data)
        hb, bb = self._hand_body[arm], self._body[block]
        # relpose = pose of body2 (block) in body1 (hand).
        pos1, quat1 = self.data.xpos[hb], self.data.xquat[hb]
        pos2, quat2 = self.data.xpos[bb], self.data.xquat[bb]
        inv1 = np.zeros(4)
        mujoco.mju_negQuat(inv1, quat1)
        rel_pos = np.zeros(3)
        mujoco.mju_rotVecQuat(rel_pos, pos2 - pos1, inv1)
        rel_quat = np.zeros(4)
        mujoco.mju_mulQuat(rel_quat, inv1, quat2)
        self.model.eq_data[eq, 0:3] = 0.0
        self.model.eq_data[eq, 3:6] = rel_pos
        self.model.eq_data[eq, 6:10] = rel_quat
        self.model.eq_data[eq, 10] = 1.0
        self.data.eq_active[eq] = 1
        self.carried[arm] = block

    def detach(self, arm: str) -> None:
        block = self.carried[arm]
        if block is not None:
            self.data.eq_active[self._carry[(arm, block)]] = 0
            self.carried[arm] = None

    # ------------------------------------------------------------------ grippers (robot trials)
    def tcp_pose(self, arm: str) -> Pose:
        s = self._tcp[arm]
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, self.data.site_xmat[s])
        return Pose(self.data.site_xpos[s].copy(), q)

    def target_pose(self, arm: str) -> Pose:
        return self.hand_pose(arm)  # the mocap body is the Cartesian target

    def set_target(self, arm: str, pos, quat) -> None:
        k = self._mocap[arm]
        self.data.mocap_pos[k] = pos
        self.data.mocap_quat[k] = quat

    def set_gripper(self, arm: str, openness: float) -> None:
        o = float(np.clip(openness, 0.0, 1.0))
        for i in self._fingers[arm]:
            self.data.ctrl[i] = FINGER_MIN + o * (FINGER_MAX - FINGER_MIN)

    def gripper_command(self, arm: str) -> float:
        i = self._fingers[arm][0]
        return float((self.data.ctrl[i] - FINGER_MIN) / (FINGER_MAX - FINGER_MIN))

    def gripper_openness(self, arm: str) -> float:
        q = np.mean([self.data.qpos[a] for a in self._finger_qadr[arm]])
        return float(np.clip((q - FINGER_MIN) / (FINGER_MAX - FINGER_MIN), 0.0, 1.0))

    def held_by(self, block: str) -> str | None:
        """The arm whose fingers squeeze the block off the table (contact with the gripper, not with the table)."""
        c = self.contacts(block)
        for a in ARMS:
            if f"{a}_gripper" in c and self.gripper_command(a) < 0.5 and "table" not in c:
                return a
        return None

    # ------------------------------------------------------------------ reset without recompiling
    def reset_to(self, layout: Layout) -> None:
        """Put the world in `layout`'s initial state. The layout must have the same blocks (same task)."""
        if [p.block.id for p in layout.placements] != self.block_ids:
            raise ValueError("reset_to needs a layout of the same task")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for p in layout.placements:
            a = self._qadr[p.block.id]
            d.qpos[a : a + 3] = p.pos
            d.qpos[a + 3 : a + 7] = quat_from_rpy(p.rpy)
        for cam in layout.cameras:
            cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, cam.name)
            x, y = cam.axes()
            mat = np.stack([x, y, np.cross(x, y)], axis=1)
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, mat.reshape(-1))
            m.cam_pos[cid], m.cam_quat[cid] = cam.pos, q
        self.layout = layout
        if self.agents == "hands":
            for a in ARMS:
                self.carried[a] = None
            d.eq_active[:] = 0
        else:
            for a in ARMS:
                start = self.spec.agent_start[a]
                self.set_target(a, start[:3], quat_from_rpy(start[3:6]))
                self.set_gripper(a, 1.0)
                for adr in self._finger_qadr[a]:  # start open, not opening
                    d.qpos[adr] = FINGER_MAX
        mujoco.mj_forward(m, d)
