"""Object-relative action targets (`--policy.action_frame=object`): each arm's target expressed in the frame of
the block its current step of the plan names.

A pick is the same motion relative to the block wherever the block lies, and a placement on a block the same
relative to that block; in world coordinates both change with every layout, which a small model trained on a few
hundred demonstrations memorizes instead of learning. So for each arm and each predicted step the action head
gives (a) which frame the target is in, one of the environment state's objects or the world, and (b) the target
in that frame: position and yaw relative to the object (roll, pitch and gripper as they are). The target is
put back into world coordinates before it leaves the policy, so the env, the normalizer and LeRobot see the same
14-D absolute action as with `world`.

Training labels (which frame each arm's action is in at each frame) come from the dataset's subtasks
(`gf.segments`: hand, object, target and the frames of each object move) and the arm's commanded targets:
    - from the arm leaving its rest pose until the move's grasp: the object it picks;
    - during the move and the release: the block it places on or against (`target`), else the world (a free
      spot on the table);
    - after the release until the arm is back at rest: the same placement frame (the retreat);
    - at rest, and anything no move explains: the world.
The rest pose is where the arm's commanded position spends most of the episode (to 1 cm). Between two moves of one
arm that never returns to rest, a frame belongs to the next pick once its target is nearer the next object than
the point where the arm let go.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch
from torch import Tensor

from lerobot_policy_gfvla.errors import GfvlaPolicyError

ARM_DIMS = 7  # x y z roll pitch yaw gripper
POSE_DIMS = 6  # per object in observation.environment_state: x y z roll pitch yaw
YAW = 5
EPS = 1e-8  # LeRobot's normalizer: (x - mean) / (std + eps)
REST_TOLERANCE = 0.02  # m: a commanded position this close to the rest pose is "at rest"
SEGMENTS_COLUMN = "gf.segments"
OBJECT_TOKEN_DIMS = (
    POSE_DIMS + 2 * 3 + 2 * 2
)  # pose, each arm's offset to it, sin/cos of each arm's yaw to it


@dataclass(frozen=True)
class ObjectMove:
    """One subtask of a dataset episode: arm `arm` moves object `obj` and lets go of it at `target` (an object
    index, or None for a free spot), between frames start and end (end exclusive)."""

    arm: int
    obj: int
    target: int | None
    start: int
    end: int


def _rest_position(xyz: np.ndarray) -> np.ndarray:
    """The commanded position an arm holds most often (rounded to 1 cm)."""
    cells, counts = np.unique(np.round(xyz / 0.01).astype(np.int64), axis=0, return_counts=True)
    return cells[int(np.argmax(counts))] * 0.01


def focus_labels(actions: np.ndarray, objects_xyz: np.ndarray, moves: list[ObjectMove]) -> np.ndarray:
    """(T, 2) frame index per frame and arm: 0..K-1 an object of the environment state, K the world.

    actions: (T, 14) commanded targets; objects_xyz: (T, K, 3) object positions; moves: the episode's subtasks."""
    t_len, k_world = actions.shape[0], objects_xyz.shape[1]
    labels = np.full((t_len, 2), k_world, dtype=np.int64)
    for arm in (0, 1):
        xyz = actions[:, arm * ARM_DIMS : arm * ARM_DIMS + 3].astype(np.float64)
        at_rest = np.linalg.norm(xyz - _rest_position(xyz), axis=1) < REST_TOLERANCE
        mine = sorted((m for m in moves if m.arm == arm), key=lambda m: m.start)
        prev_end, prev_place = 0, None
        for move in mine:
            start, end = max(move.start, prev_end), min(move.end, t_len)
            gap = np.arange(prev_end, start)
            if gap.size:
                rest = gap[at_rest[gap]]
                if rest.size:
                    if prev_place is not None:
                        labels[gap[gap < rest[0]], arm] = prev_place
                    labels[gap[gap > rest[-1]], arm] = move.obj
                elif prev_place is None:
                    labels[gap, arm] = move.obj
                else:
                    to_next = np.linalg.norm(xyz[gap] - objects_xyz[gap, move.obj], axis=1)
                    to_release = np.linalg.norm(xyz[gap] - xyz[prev_end - 1], axis=1)
                    switch = np.flatnonzero(to_next < to_release)
                    first = gap[switch[0]] if switch.size else start
                    labels[gap[gap < first], arm] = prev_place
                    labels[gap[gap >= first], arm] = move.obj
            place = k_world if move.target is None else move.target
            labels[start:end, arm] = place
            prev_end, prev_place = end, place
        if prev_place is not None and prev_end < t_len:
            tail = np.arange(prev_end, t_len)
            rest = tail[at_rest[tail]]
            labels[tail[tail < (rest[0] if rest.size else t_len)], arm] = prev_place
    return labels


def _moves_of(segments: dict, objects: list[str], arms: list[str], where: str) -> list[ObjectMove]:
    moves = []
    for sub in segments.get("subtasks") or []:
        hand = str(sub.get("hand", ""))
        arm = next((i for i, a in enumerate(arms) if hand.startswith(a)), None)
        if arm is None or sub.get("object") not in objects:
            raise GfvlaPolicyError(
                f"{where}: subtask {sub.get('label')!r} names hand {hand!r} or object {sub.get('object')!r}, "
                f"which the dataset's state ({arms}) or environment state ({objects}) does not have; "
                "reconvert the dataset, or pass --policy.action_frame=world"
            )
        target = sub.get("target")
        moves.append(
            ObjectMove(
                arm,
                objects.index(sub["object"]),
                objects.index(target) if target in objects else None,
                int(sub["start_frame"]),
                int(sub["end_frame"]),
            )
        )
    return moves


def read_focus_labels(root: Path, objects: list[str], arms: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(indices, labels): every frame's global `index` and its (2,) frame labels, from `root/data/*/*.parquet`."""
    files = sorted(Path(root).glob("data/*/*.parquet"))
    if not files:
        raise GfvlaPolicyError(
            f"{root}: no data/*/*.parquet files; pass the dataset's folder as --dataset.root"
        )
    columns = ["index", "episode_index", "frame_index", "action", "observation.environment_state"]
    all_index, all_labels = [], []
    for f in files:
        names = pq.read_schema(f).names
        if SEGMENTS_COLUMN not in names or "observation.environment_state" not in names:
            raise GfvlaPolicyError(
                f"{f}: no {SEGMENTS_COLUMN} or observation.environment_state column, so the arms' frames are "
                "unknown; convert the recordings with gfvla, or pass --policy.action_frame=world"
            )
        table = pq.read_table(f, columns=[*columns, SEGMENTS_COLUMN])
        episodes = table.column("episode_index").to_numpy()
        for ep in np.unique(episodes):
            rows = np.flatnonzero(episodes == ep)
            part = table.take(rows)
            order = np.argsort(part.column("frame_index").to_numpy())
            part = part.take(order)
            where = f"{f.name} episode {int(ep)}"
            segments = json.loads(part.column(SEGMENTS_COLUMN)[0].as_py() or "{}")
            actions = np.asarray(part.column("action").to_pylist(), dtype=np.float64)
            env = np.asarray(part.column("observation.environment_state").to_pylist(), dtype=np.float64)
            objects_xyz = env.reshape(len(env), -1, POSE_DIMS)[:, :, :3]
            labels = focus_labels(actions, objects_xyz, _moves_of(segments, objects, arms, where))
            all_index.append(part.column("index").to_numpy())
            all_labels.append(labels)
    return np.concatenate(all_index), np.concatenate(all_labels)


def wrap_angle(x: Tensor) -> Tensor:
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


@dataclass(frozen=True)
class Frames:
    """Per sample, the anchors of every frame an arm's target can be expressed in, in action units:
    (B, 2 arms, K + 1 frames, 7); frame K (the world) is the action mean, so a world target is the normalized
    action itself."""

    anchors: Tensor
    mean: Tensor  # (2, 7) the action's normalization mean per arm
    scale: Tensor  # (2, 7) its std + eps

    @staticmethod
    def build(objects: Tensor, act_mean: Tensor, act_std: Tensor) -> Frames:
        """objects: (B, K, 6) object poses in world units."""
        b, k = objects.shape[:2]
        mean = act_mean.reshape(2, ARM_DIMS)
        anchors = mean[None, :, None, :].expand(b, 2, k + 1, ARM_DIMS).clone()
        anchors[:, :, :k, 0:3] = objects[:, None, :, 0:3]
        anchors[:, :, :k, YAW] = objects[:, None, :, YAW]
        return Frames(anchors, mean, act_std.reshape(2, ARM_DIMS) + EPS)

    def to_frame(self, action: Tensor, frame: Tensor) -> Tensor:
        """Normalized world actions (B, S, 14) -> the head's targets in `frame` (B, S, 2) coordinates."""
        b, s = action.shape[:2]
        world = action.reshape(b, s, 2, ARM_DIMS) * self.scale + self.mean
        anchor = self._select(frame)
        rel = world - anchor
        is_object = (frame < self.anchors.shape[2] - 1)[..., None]
        rel_yaw = torch.where(is_object[..., 0], wrap_angle(rel[..., YAW]), rel[..., YAW])
        rel = torch.cat([rel[..., :YAW], rel_yaw[..., None], rel[..., YAW + 1 :]], dim=-1)
        return (rel / self.scale).reshape(b, s, 2 * ARM_DIMS)

    def to_world(self, pred: Tensor, frame: Tensor) -> Tensor:
        """The head's targets (B, S, 14) in `frame` (B, S, 2) -> normalized world actions (B, S, 14)."""
        b, s = pred.shape[:2]
        world = pred.reshape(b, s, 2, ARM_DIMS) * self.scale + self._select(frame)
        yaw = wrap_angle(world[..., YAW])
        world = torch.cat([world[..., :YAW], yaw[..., None], world[..., YAW + 1 :]], dim=-1)
        return ((world - self.mean) / self.scale).reshape(b, s, 2 * ARM_DIMS)

    def _select(self, frame: Tensor) -> Tensor:
        """(B, S, 2) frame indices -> (B, S, 2, 7) anchors."""
        b, s = frame.shape[:2]
        anchors = self.anchors[:, None].expand(b, s, *self.anchors.shape[1:])
        idx = frame[..., None, None].expand(b, s, 2, 1, ARM_DIMS)
        return torch.gather(anchors, 3, idx).squeeze(3)


def object_tokens_input(objects: Tensor, state: Tensor) -> Tensor:
    """(B, K, OBJECT_TOKEN_DIMS): each object's pose and where each arm is relative to it (positions in dm, so
    that a table's extent is a few units; yaw as sin/cos)."""
    arms = state.reshape(state.shape[0], 2, ARM_DIMS)
    parts = [objects]
    for a in (0, 1):
        parts.append((arms[:, None, a, 0:3] - objects[..., 0:3]) * 10.0)
    for a in (0, 1):
        d = arms[:, None, a, YAW] - objects[..., YAW]
        parts += [torch.sin(d)[..., None], torch.cos(d)[..., None]]
    return torch.cat(parts, dim=-1)
