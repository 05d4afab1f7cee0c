"""Pick and place skills per arm: the scripted expert's primitives as generators of 5 Hz Cartesian commands.

A skill is a generator that updates one arm's 7-D command (x, y, z, roll, pitch, yaw, gripper) in
`ArmCommands` and yields once per control step; the caller steps the env with both arms' commands after every
yield, so two skills advanced in the same tick move both arms at once. Skills read the true block poses
(privileged, as the expert does): the block's pose before the grasp, its in-hand offset after the lift.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from lerobot_env_gfvla.blocks import SHAPES
from lerobot_env_gfvla.expert import HOME, Z_SAFE, fold_yaw
from lerobot_env_gfvla.geometry import rot_from_quat, wrap
from lerobot_env_gfvla.motion import cartesian_move
from lerobot_env_gfvla.scene import ARMS, FINGER_MAX, FINGER_MIN
from lerobot_env_gfvla.sim import BlockWorld
from lerobot_env_gfvla.success import footprint, polygon_gap

Skill = Iterator[None]


@dataclass(frozen=True)
class Goal:
    """Where a block's centre must end, and its yaw (roll = pitch = 0)."""

    pos: np.ndarray
    yaw: float


class ArmCommands:
    """The current 7-D command of each arm; `action()` is the env's 14-D action (left first)."""

    def __init__(self, world: BlockWorld):
        self.cmd = {a: np.array([*world.tcp_pose(a).pos, 0.0, 0.0, 0.0, 1.0]) for a in ARMS}

    def action(self) -> np.ndarray:
        return np.concatenate([self.cmd[a] for a in ARMS]).astype(np.float32)


def move(
    cmds: ArmCommands,
    arm: str,
    pos,
    yaw: float | None = None,
    grip: float | None = None,
    duration: float | None = None,
    dt: float = 0.2,
    min_s: float = 0.4,
) -> Skill:
    """Minimum-jerk Cartesian move of one arm to `pos` (and yaw / gripper), one command per control step."""
    yield from cartesian_move(cmds.cmd, arm, pos, yaw, grip, duration, dt, min_s)


def wait(seconds: float, dt: float = 0.2) -> Skill:
    for _ in range(max(1, int(round(seconds / dt)))):
        yield


def grasp_yaw(world: BlockWorld, block: str, goal: Goal | None, placed: list[str]) -> float:
    """Wrist yaw for the grasp: the fingers close along the shape's grasp axis; where the shape allows two
    axes (a cube), the one whose pads stay farthest from the blocks already placed near the goal."""
    shape = SHAPES[world.block_shape[block]]
    byaw = float(world.block_pose(block).rpy[2])
    base = byaw + (np.pi / 2 if shape.grasp_axis == "x" else 0.0)
    options = [base, base + np.pi / 2] if shape.symmetry == 4 else [base]
    if len(options) == 1 or not placed or goal is None:
        return fold_yaw(options[0])
    half = shape.grasp_width() / 2
    square = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * 0.012

    def clearance(gyaw: float) -> float:
        tool = goal.yaw + (gyaw - byaw)  # wrist yaw at the goal, up to in-hand slip
        axis = np.array([-np.sin(tool), np.cos(tool)])
        best = np.inf
        for side in (-1, 1):
            pad = np.asarray(goal.pos[:2]) + side * axis * (half + 0.01) + square
            for other in placed:
                op = world.block_pose(other)
                best = min(best, polygon_gap(pad, footprint(op.pos, op.quat, world.block_shape[other])))
        return best

    return fold_yaw(max(options, key=clearance))


def pick(
    world: BlockWorld,
    cmds: ArmCommands,
    arm: str,
    block: str,
    goal: Goal | None = None,
    placed: tuple[str, ...] = (),
    dt: float = 0.2,
) -> Skill:
    """Open above the block, descend, close, lift to the carrying height."""
    pose = world.block_pose(block)
    gyaw = grasp_yaw(world, block, goal, list(placed))
    yield from move(cmds, arm, [*pose.pos[:2], Z_SAFE], gyaw, 1.0, dt=dt)
    pose = world.block_pose(block)  # re-read: neighbours may have nudged it
    yield from move(cmds, arm, [*pose.pos[:2], pose.pos[2] + 0.05], duration=0.6, dt=dt)
    yield from move(cmds, arm, pose.pos, duration=0.6, dt=dt)
    yield from move(cmds, arm, pose.pos, grip=0.0, duration=0.6, dt=dt)
    yield from move(cmds, arm, [*pose.pos[:2], pose.pos[2] + 0.06], duration=0.6, dt=dt)
    yield from move(cmds, arm, [*pose.pos[:2], Z_SAFE], duration=0.6, dt=dt)


def place(
    world: BlockWorld,
    cmds: ArmCommands,
    arm: str,
    block: str,
    goal_fn,
    placed: tuple[str, ...] = (),
    dt: float = 0.2,
) -> Skill:
    """Carry the held block over its goal (in-hand offset compensated), set it down, release, go home.
    `goal_fn()` gives the goal now (a relative goal follows its reference block). A block not in this arm's
    fingers (a retry after a failed placement) is grasped again first."""
    if world.held_by(block) != arm:
        yield from move(cmds, arm, [*cmds.cmd[arm][:2], Z_SAFE], grip=1.0, duration=0.4, dt=dt)
        yield from pick(world, cmds, arm, block, goal_fn(), placed, dt)
    shape = SHAPES[world.block_shape[block]]
    goal: Goal = goal_fn()
    # In-hand offset of the block, in the TCP's yaw frame, measured now that it hangs in the fingers.
    tcp, bp = world.tcp_pose(arm), world.block_pose(block)
    tyaw = float(tcp.rpy[2])
    off = rot_from_quat([np.cos(tyaw / 2), 0, 0, np.sin(tyaw / 2)]).inv().apply(bp.pos - tcp.pos)
    dyaw = float(wrap(bp.rpy[2] - tyaw))
    sym = 2 * np.pi / shape.symmetry
    # Among the goal's symmetric yaws, the one the wrist reaches with the smallest turn.
    cands = [goal.yaw + k * sym - dyaw for k in range(-shape.symmetry, shape.symmetry + 1)]
    tyaw_goal = float(
        wrap(min(cands, key=lambda y: abs(wrap(y - tyaw)) + 10 * (abs(wrap(y)) > np.pi / 2 + 1e-6)))
    )
    c, s = np.cos(tyaw_goal), np.sin(tyaw_goal)
    off_w = np.array([c * off[0] - s * off[1], s * off[0] + c * off[1], off[2]])
    target = np.asarray(goal.pos) - off_w
    yield from move(cmds, arm, [*target[:2], Z_SAFE], tyaw_goal, dt=dt)
    yield from move(cmds, arm, [*target[:2], target[2] + 0.04], duration=0.8, dt=dt)
    yield from move(cmds, arm, [*target[:2], target[2] + 0.003], duration=0.6, dt=dt)
    # Open just clear of the block first (neighbours may sit 1 cm away), fully once above it.
    release = (shape.grasp_width() / 2 + 0.006 - FINGER_MIN) / (FINGER_MAX - FINGER_MIN)
    yield from move(cmds, arm, [*target[:2], target[2] + 0.003], grip=release, duration=0.4, dt=dt)
    yield from wait(0.2, dt)
    yield from move(cmds, arm, [*target[:2], target[2] + 0.06], duration=0.6, dt=dt)
    yield from move(cmds, arm, [*cmds.cmd[arm][:2], Z_SAFE], grip=1.0, duration=0.4, dt=dt)
    yield from move(cmds, arm, HOME[arm], 0.0, dt=dt)
