"""The dual-arm robot expert: executes the plan through Cartesian waypoints at the 5 Hz command rate, reading
the true block poses (it is privileged) and compensating the in-hand offset it measures after each lift."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from lerobot_env_gfvla.blocks import SHAPES
from lerobot_env_gfvla.geometry import rot_from_quat, wrap
from lerobot_env_gfvla.motion import cartesian_move
from lerobot_env_gfvla.plan import make_plan
from lerobot_env_gfvla.scene import FINGER_MAX, FINGER_MIN
from lerobot_env_gfvla.success import footprint, polygon_gap

Z_SAFE = 0.25  # TCP height for carrying: clears a 3-block tower with a block in hand
HOME = {"left": np.array([-0.25, -0.38, 0.25]), "right": np.array([0.25, -0.38, 0.25])}


def fold_yaw(y: float) -> float:
    """Grippers act the same when turned by pi: keep yaw commands in (-pi/2, pi/2] to avoid wrapping."""
    y = float(wrap(y))
    if y > np.pi / 2:
        y -= np.pi
    elif y <= -np.pi / 2:
        y += np.pi
    return y


class ScriptedExpert:
    """`act()` returns the next 14-D action (left x y z roll pitch yaw g, right ...); call once per env step."""

    def __init__(self, env):
        self.env = env  # a GfvlaBlocksEnv (unwrapped)
        self.dt = env.control_dt
        self._gen: Iterator[np.ndarray] | None = None

    def reset(self) -> None:
        w = self.env.world
        self.cmd = {a: np.array([*w.tcp_pose(a).pos, 0.0, 0.0, 0.0, 1.0]) for a in ("left", "right")}
        self.plan = make_plan(self.env.layout)
        self._gen = self._script()

    def act(self) -> np.ndarray:
        if self._gen is None:
            self.reset()
        return next(self._gen)

    def _action(self) -> np.ndarray:
        return np.concatenate([self.cmd["left"], self.cmd["right"]]).astype(np.float32)

    def _move(
        self,
        arm: str,
        pos,
        yaw: float | None = None,
        grip: float | None = None,
        duration: float | None = None,
        min_s: float = 0.4,
    ) -> Iterator[np.ndarray]:
        for _ in cartesian_move(self.cmd, arm, pos, yaw, grip, duration, self.dt, min_s):
            yield self._action()

    def _wait(self, seconds: float) -> Iterator[np.ndarray]:
        for _ in range(max(1, int(round(seconds / self.dt)))):
            yield self._action()

    def _grasp_yaw(self, step, byaw: float, placed: list) -> float:
        """Wrist yaw for the grasp: the fingers must close along the shape's grasp axis; where the shape
        allows two axes (a cube), take the one whose pads stay farthest from blocks already placed near the slot."""
        w = self.env.world
        shape = SHAPES[w.block_shape[step.block]]
        base = byaw + (np.pi / 2 if shape.grasp_axis == "x" else 0.0)
        options = [base, base + np.pi / 2] if shape.symmetry == 4 else [base]
        if len(options) == 1 or not placed:
            return fold_yaw(options[0])
        half = shape.grasp_width() / 2

        def clearance(gyaw: float) -> float:
            tool = step.slot.yaw + (gyaw - byaw)  # wrist yaw at the slot, up to in-hand slip
            axis = np.array([-np.sin(tool), np.cos(tool)])
            best = np.inf
            for side in (-1, 1):
                c = np.asarray(step.slot.pos[:2]) + side * axis * (half + 0.01)
                pad = (
                    footprint([*c, 0], [np.cos(tool / 2), 0, 0, np.sin(tool / 2)], "cube") * 0
                    + c
                    + np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * 0.012
                )
                for other in placed:
                    op = w.block_pose(other.block)
                    best = min(best, polygon_gap(pad, footprint(op.pos, op.quat, w.block_shape[other.block])))
            return best

        return fold_yaw(max(options, key=clearance))

    def _script(self) -> Iterator[np.ndarray]:
        w = self.env.world
        for arm in ("left", "right"):
            yield from self._move(arm, HOME[arm], 0.0, 1.0, duration=0.6)
        placed: list = []
        for step in self.plan:
            arm, b = step.arm, step.block
            shape = SHAPES[w.block_shape[b]]
            pose = w.block_pose(b)
            byaw = float(pose.rpy[2])
            gyaw = self._grasp_yaw(step, byaw, placed)
            yield from self._move(arm, [*pose.pos[:2], Z_SAFE], gyaw, 1.0)
            pose = w.block_pose(b)  # re-read: neighbours may have nudged it
            yield from self._move(arm, [*pose.pos[:2], pose.pos[2] + 0.05], duration=0.6)
            yield from self._move(arm, pose.pos, duration=0.6)
            yield from self._move(arm, pose.pos, grip=0.0, duration=0.6)
            yield from self._move(arm, [*pose.pos[:2], pose.pos[2] + 0.06], duration=0.6)
            yield from self._move(arm, [*pose.pos[:2], Z_SAFE], duration=0.6)
            # In-hand offset of the block, in the TCP's yaw frame, measured now that it hangs in the fingers.
            tcp, bp = w.tcp_pose(arm), w.block_pose(b)
            tyaw = float(tcp.rpy[2])
            off = rot_from_quat([np.cos(tyaw / 2), 0, 0, np.sin(tyaw / 2)]).inv().apply(bp.pos - tcp.pos)
            dyaw = float(wrap(bp.rpy[2] - tyaw))
            sym = 2 * np.pi / shape.symmetry
            goal_yaw = step.slot.yaw
            # Among the slot's symmetric yaws, take the one the wrist reaches with the smallest turn.
            cands = [goal_yaw + k * sym - dyaw for k in range(-shape.symmetry, shape.symmetry + 1)]
            tyaw_goal = min(cands, key=lambda y: abs(wrap(y - tyaw)) + 10 * (abs(wrap(y)) > np.pi / 2 + 1e-6))
            tyaw_goal = float(wrap(tyaw_goal))
            c, s = np.cos(tyaw_goal), np.sin(tyaw_goal)
            off_w = np.array([c * off[0] - s * off[1], s * off[0] + c * off[1], off[2]])
            place = np.asarray(step.slot.pos) - off_w
            yield from self._move(arm, [*place[:2], Z_SAFE], tyaw_goal)
            yield from self._move(arm, [*place[:2], place[2] + 0.04], duration=0.8)
            yield from self._move(arm, [*place[:2], place[2] + 0.003], duration=0.6)
            # Open just clear of the block first (neighbours may sit 1 cm away), fully once above it.
            release = (shape.grasp_width() / 2 + 0.006 - FINGER_MIN) / (FINGER_MAX - FINGER_MIN)
            yield from self._move(arm, [*place[:2], place[2] + 0.003], grip=release, duration=0.4)
            yield from self._wait(0.2)
            yield from self._move(arm, [*place[:2], place[2] + 0.06], duration=0.6)
            yield from self._move(arm, [*self.cmd[arm][:2], Z_SAFE], grip=1.0, duration=0.4)
            placed.append(step)
            yield from self._move(arm, HOME[arm], 0.0)
        while True:
            yield self._action()
