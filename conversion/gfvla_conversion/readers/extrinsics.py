"""Camera extrinsics of a trial: the topic map's `T_world_camera`, else the bag's static transform tree, else
unknown.

`/tf_static` (tf2_msgs/msg/TFMessage, geometry_msgs/TransformStamped each: header.frame_id = parent,
child_frame_id, transform = the child's pose in the parent) is read once; the camera's pose is the chain of
transforms from the world frame (the frame the state poses are in) to the CameraInfo's frame_id (by ROS
convention the optical frame: x right, y down, z forward, OpenCV's). A camera whose frame the tree does not
reach gets no extrinsics (stored as unknown, never as identity).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

TF_STATIC_TOPIC = "/tf_static"
TF_TYPES = ("tf2_msgs/msg/TFMessage",)


@dataclass(frozen=True)
class StaticTransform:
    parent: str
    child: str
    T_parent_child: np.ndarray  # 4x4


def transform_of(translation, rotation_xyzw) -> np.ndarray:
    q = np.asarray(rotation_xyzw, dtype=np.float64)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()
    T[:3, 3] = np.asarray(translation, dtype=np.float64)
    return T


def from_messages(messages) -> list[StaticTransform]:
    """Static transforms from decoded TFMessage messages (zero quaternions and non-finite values are skipped)."""
    out = []
    for msg in messages:
        for ts in getattr(msg, "transforms", []):
            t, r = ts.transform.translation, ts.transform.rotation
            vals = [t.x, t.y, t.z, r.x, r.y, r.z, r.w]
            if not np.all(np.isfinite(vals)) or np.linalg.norm(vals[3:]) < 1e-9:
                continue
            out.append(
                StaticTransform(
                    ts.header.frame_id.lstrip("/"),
                    ts.child_frame_id.lstrip("/"),
                    transform_of(vals[:3], vals[3:]),
                )
            )
    return out


def lookup(transforms: list[StaticTransform], target: str, source: str) -> np.ndarray | None:
    """T_target_source (the pose of frame `source` in frame `target`) through the tree, or None if unreachable."""
    target, source = target.lstrip("/"), source.lstrip("/")
    if target == source:
        return np.eye(4)
    edges: dict[str, list[tuple[str, np.ndarray]]] = {}
    for tf in transforms:  # edge a -> b carries T_a_b
        edges.setdefault(tf.parent, []).append((tf.child, tf.T_parent_child))
        edges.setdefault(tf.child, []).append((tf.parent, np.linalg.inv(tf.T_parent_child)))
    seen = {target}
    todo = deque([(target, np.eye(4))])
    while todo:
        frame, T_target_frame = todo.popleft()
        for nxt, T_frame_next in edges.get(frame, []):
            if nxt in seen:
                continue
            T = T_target_frame @ T_frame_next
            if nxt == source:
                return T
            seen.add(nxt)
            todo.append((nxt, T))
    return None
