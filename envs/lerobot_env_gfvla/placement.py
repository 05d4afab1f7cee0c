"""Where a `PlaceObjDual` side puts its block in the current scene: the absolute pose, or the pose relative to
the block it was placed against (`relative.to`), read from that block's pose when the placement starts.

A relative placement carries `offset` = [dx, dy, dz, dyaw]: the object's centre in the reference block's yaw
frame and the yaw difference, so a plan recorded in one layout puts the block in the same relation in another one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gfvla_data.errors import GfvlaError
from lerobot_env_gfvla.blocks import SHAPES
from lerobot_env_gfvla.geometry import wrap
from lerobot_env_gfvla.sim import BlockWorld
from lerobot_env_gfvla.skills import Goal

PLACEMENT_MODES = ("plan", "absolute")  # plan: relative where the plan gives one, absolute otherwise


@dataclass(frozen=True)
class Placement:
    object: str
    pose: tuple[float, ...] | None  # absolute x, y, z, roll, pitch, yaw (table frame)
    relative_to: str | None = None
    offset: tuple[float, float, float, float] | None = None  # dx, dy, dz in the reference's yaw frame, dyaw
    ref_yaw: float | None = None  # the reference's yaw when the offset was taken

    @property
    def reference(self) -> str | None:
        return self.relative_to if self.offset is not None else None

    def goal(self, world: BlockWorld, mode: str = "plan", reference_placed: bool = False) -> Goal:
        """The goal in the current scene. `reference_placed`: the reference is a block this plan placed, at
        one of its symmetric yaws (the skill turns the wrist the least), so its yaw is read as the equivalent
        nearest the recorded one; a reference nobody moved keeps the yaw it has (a new layout may really turn it)."""
        if mode == "plan" and self.reference is not None:
            ref = world.block_pose(self.reference)
            ryaw = float(ref.rpy[2])
            if self.ref_yaw is not None and reference_placed:
                period = 2 * np.pi / SHAPES[world.block_shape[self.reference]].symmetry
                ryaw = (
                    self.ref_yaw + float(wrap(ryaw - self.ref_yaw + period / 2) % period - period / 2)
                    if period < 2 * np.pi
                    else ryaw
                )
            c, s = np.cos(ryaw), np.sin(ryaw)
            dx, dy, dz, dyaw = self.offset
            pos = np.array([ref.pos[0] + c * dx - s * dy, ref.pos[1] + s * dx + c * dy, ref.pos[2] + dz])
            return Goal(pos, float(wrap(ryaw + dyaw)))
        return Goal(np.asarray(self.pose[:3], dtype=float), float(self.pose[5]))

    def describe(self, mode: str = "plan") -> str:
        if mode == "plan" and self.reference is not None:
            return f"{self.object} relative to {self.reference}"
        return f"{self.object} at ({', '.join(f'{v:.3f}' for v in self.pose[:3])})"


def placement_from_param(value, where: str) -> Placement:
    """A `PlaceObjDual` side (`{"object", "target", "pose", "relative"?}`) as a Placement; one-line errors."""
    if not isinstance(value, dict) or "object" not in value:
        raise GfvlaError(
            f"{where}: a PlaceObjDual side must be {{'object': ..., 'pose': [x, y, z, roll, pitch, yaw]}}, "
            f"got {value!r}"
        )
    pose = value.get("pose")
    rel = value.get("relative")
    if pose is not None and (
        not isinstance(pose, (list, tuple)) or len(pose) != 6 or not all(np.isfinite(float(v)) for v in pose)
    ):
        raise GfvlaError(f"{where}: pose must be 6 finite numbers [x, y, z, roll, pitch, yaw], got {pose!r}")
    offset = to = ref_yaw = None
    if rel is not None:
        if not isinstance(rel, dict) or "to" not in rel or len(rel.get("offset") or []) != 4:
            raise GfvlaError(
                f"{where}: relative must be {{'to': BLOCK, 'offset': [dx, dy, dz, dyaw]}}, got {rel!r}"
            )
        to, offset = str(rel["to"]), tuple(float(v) for v in rel["offset"])
        ref_yaw = None if rel.get("ref_yaw") is None else float(rel["ref_yaw"])
    if pose is None and offset is None:
        raise GfvlaError(
            f"{where}: {value['object']} has neither a pose nor a relative placement; give one of them"
        )
    return Placement(
        str(value["object"]), None if pose is None else tuple(float(v) for v in pose), to, offset, ref_yaw
    )
