"""The topic map (trial recipe): which bag topics become which dataset features, as typed dataclasses.

A recipe is YAML (format `gfvla.topic_map/1`); `recipes/gfvla_sim_trials.yaml` is the one for the simulated world.

    format: gfvla.topic_map/1
    fps: 30                      # target grid (default 30): the engine's analysis runs at this rate
    dataset_fps: 5               # optional: the dataset's frame rate when it is below fps (the control rate for
                                 # training): frames at the command instants, see gfvla_conversion.readers.timebase
    span: /camera/top/image_raw/compressed   # stream whose first..last stamp is the episode; "common" = the
                                 # overlap of every required stream (the default)
    max_gap_s: 0.1               # default largest allowed gap between neighbouring samples, any stream
    cameras:
      top: {topic: /camera/top/image_raw/compressed, info: /camera/top/camera_info, frame_id: camera_top,
            max_gap_s: 0.1, T_world_camera: [[...4x4...]]}      # info, frame_id, T_world_camera optional
    state:                       # every DUAL_ARM_NAMES slot exactly once over poses + joints
      poses:
        left:  {topic: /left_arm/ee_pose, frame_id: world, position_unit: m}     # m | mm
        right: {topic: /right_arm/ee_pose, frame_id: world}
      joints:
        - topic: /grippers/joint_states
          slots: {left_gripper: left_gripper, right_gripper: right_gripper}   # slot: JointState name
          unit: "1"              # m | mm (x y z slots) | rad | deg (angle slots) | "1" (gripper)
          range: [0.0, 1.0]      # gripper only: raw [closed, open] mapped to [0, 1]
    action:                      # same shape as state; interpolation defaults to hold (commands)
      max_gap_s: 0.5             # a section may set its own default
      poses: {...}
      joints: [...]
    instruction: {topic: /instruction, default: null}    # default used when the bag has no message
    entities:
      hands:   [{id: left_gripper, arm: left, label: gripper}, {id: right_gripper, arm: right, label: gripper}]
      objects: [{id: block_a, label: red block, topic: /objects/block_a/pose, frame_id: world}]
      discover_objects: {topic: "/objects/{id}/pose", frame_id: world, labels: {block_a: red block}}

Every stream takes optional `max_gap_s` and `interpolation` (`linear` = linear positions + slerp orientations,
`hold` = hold the last sample). Loading validates everything once; a bad recipe is one `TopicMapError` line.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from gfvla_conversion.common.episode import ARM_FIELDS, DUAL_ARM_NAMES
from gfvla_conversion.common.errors import TopicMapError
from gfvla_conversion.readers.timebase import is_whole_fps
from gfvla_data.fileio import read_document

FORMAT = "gfvla.topic_map/1"
ARMS = ("left", "right")
Interpolation = Literal["linear", "hold"]
POSITION_UNITS = {"m": 1.0, "mm": 0.001}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
DEFAULT_FPS = 30.0
DEFAULT_MAX_GAP_S = 0.1
DEFAULT_ACTION_MAX_GAP_S = 0.5  # commands come at ~5 Hz and are held between updates


@dataclass(frozen=True)
class CameraStream:
    name: str
    topic: str
    info_topic: str | None
    frame_id: str | None  # expected camera_info frame_id; None = not checked
    max_gap_s: float
    T_world_camera: np.ndarray | None = None


@dataclass(frozen=True)
class PoseStream:
    """A PoseStamped topic feeding one arm's x y z roll pitch yaw."""

    arm: str
    topic: str
    frame_id: str | None
    position_scale: float  # to metres
    max_gap_s: float
    interpolation: Interpolation

    @property
    def slots(self) -> tuple[str, ...]:
        return tuple(f"{self.arm}_{f}" for f in ARM_FIELDS[:6])


@dataclass(frozen=True)
class JointSlot:
    slot: str  # a DUAL_ARM_NAMES entry
    joint: str  # JointState name
    scale: float  # value = raw * scale + offset
    offset: float


@dataclass(frozen=True)
class JointStream:
    """A JointState topic feeding named 14-D slots (grippers, usually)."""

    topic: str
    joints: tuple[JointSlot, ...]
    max_gap_s: float
    interpolation: Interpolation

    @property
    def slots(self) -> tuple[str, ...]:
        return tuple(j.slot for j in self.joints)


Stream = PoseStream | JointStream


@dataclass(frozen=True)
class HandEntity:
    id: str
    arm: str
    label: str


@dataclass(frozen=True)
class ObjectStream:
    id: str
    label: str
    topic: str
    frame_id: str | None
    position_scale: float
    max_gap_s: float


@dataclass(frozen=True)
class ObjectDiscovery:
    """Objects found per bag from a topic pattern with one `{id}` placeholder."""

    pattern: str
    frame_id: str | None
    position_scale: float
    max_gap_s: float
    labels: dict[str, str]

    def match(self, topic: str) -> str | None:
        head, tail = self.pattern.split("{id}")
        m = re.fullmatch(re.escape(head) + r"([^/]+)" + re.escape(tail), topic)
        return m.group(1) if m else None

    def stream(self, object_id: str) -> ObjectStream:
        return ObjectStream(
            object_id,
            self.labels.get(object_id, object_id),
            self.pattern.replace("{id}", object_id),
            self.frame_id,
            self.position_scale,
            self.max_gap_s,
        )


@dataclass(frozen=True)
class TopicMap:
    source: str
    fps: float
    span: str  # a topic, or "common"
    cameras: tuple[CameraStream, ...]
    state: tuple[Stream, ...]
    action: tuple[Stream, ...]
    instruction_topic: str | None
    instruction_default: str | None
    hands: tuple[HandEntity, ...]
    objects: tuple[ObjectStream, ...]
    discover_objects: ObjectDiscovery | None = None
    dataset_fps: float | None = None  # None: the dataset's frames are the fps grid

    def required_topics(self) -> list[str]:
        """Topics the bag must hold (cameras, state, action); objects, camera_info and instruction may be absent."""
        return [c.topic for c in self.cameras] + [s.topic for s in (*self.state, *self.action)]

    def wanted_topics(self) -> list[str]:
        out = self.required_topics() + [c.info_topic for c in self.cameras if c.info_topic]
        out += [o.topic for o in self.objects]
        if self.instruction_topic:
            out.append(self.instruction_topic)
        if self.discover_objects:
            out.append(self.discover_objects.pattern)
        return out


class _Reader:
    """Typed access to one YAML mapping, with errors naming the recipe file and the key path."""

    def __init__(self, source: str, data: Any, where: str):
        self.source, self.where = source, where
        if not isinstance(data, dict):
            self.fail(f"must be a mapping, got {type(data).__name__}")
        self.data = data

    def fail(self, msg: str) -> None:
        where = f"{self.where}: " if self.where else ""
        raise TopicMapError(f"{self.source}: {where}{msg}")

    def only(self, *allowed: str) -> None:
        extra = sorted(str(k) for k in self.data if k not in allowed)
        if extra:
            self.fail(f"unknown key(s) {extra}; allowed: {list(allowed)}")

    def sub(self, key: str, default: Any = None) -> _Reader:
        return _Reader(self.source, self.data.get(key, {} if default is None else default), self._path(key))

    def _path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def text(self, key: str, default: Any = ..., allow_none: bool = False) -> str | None:
        if key not in self.data or (self.data[key] is None and allow_none):
            if default is ...:
                self.fail(f"missing key {key!r}")
            return default
        v = self.data[key]
        if not isinstance(v, str) or not v:
            self.fail(f"{key} must be a non-empty string, got {v!r}")
        return v

    def num(self, key: str, default: float, positive: bool = True) -> float:
        v = self.data.get(key, default)
        if (
            isinstance(v, bool)
            or not isinstance(v, (int, float))
            or not math.isfinite(v)
            or (positive and v <= 0)
        ):
            self.fail(f"{key} must be a positive number, got {v!r}")
        return float(v)

    def choice(self, key: str, options: dict[str, float] | tuple[str, ...], default: str) -> str:
        v = self.data.get(key, default)
        if v not in options:
            self.fail(f"{key} {v!r} is not one of {list(options)}")
        return v


def load_topic_map(path: str | Path) -> TopicMap:
    """Read and validate a topic map YAML file."""
    path = Path(path)
    if not path.is_file():
        raise TopicMapError(
            f"{path}: no such topic map; pass a recipe YAML such as recipes/gfvla_sim_trials.yaml"
        )
    data = read_document(path, "yaml", TopicMapError)
    return topic_map_from_dict(data, source=str(path))


def topic_map_from_dict(data: Any, source: str = "<topic map>") -> TopicMap:
    root = _Reader(source, data, "")
    root.only(
        "format",
        "fps",
        "dataset_fps",
        "span",
        "max_gap_s",
        "cameras",
        "state",
        "action",
        "instruction",
        "entities",
    )
    fmt = root.data.get("format", FORMAT)
    if fmt != FORMAT:
        root.fail(f"format {fmt!r} is not {FORMAT!r}; this gfvla reads {FORMAT} topic maps")
    fps = root.num("fps", DEFAULT_FPS)
    if not is_whole_fps(fps):
        root.fail(f"fps {fps:g} must be a whole number; LeRobot datasets have an integer fps")
    dataset_fps = root.num("dataset_fps", fps) if root.data.get("dataset_fps") is not None else None
    if dataset_fps is not None and (
        not is_whole_fps(dataset_fps) or dataset_fps > fps or round(fps) % round(dataset_fps)
    ):
        root.fail(
            f"dataset_fps {dataset_fps:g} must be a whole number that divides fps {fps:g} (e.g. 5 for 30)"
        )
    gap = root.num("max_gap_s", DEFAULT_MAX_GAP_S)

    cams_r = root.sub("cameras")
    cameras = tuple(_camera(cams_r, str(name), gap) for name in cams_r.data)
    state = _streams(root.sub("state"), gap, "linear")
    action = _streams(root.sub("action"), DEFAULT_ACTION_MAX_GAP_S, "hold")

    instr = root.data.get("instruction")
    if isinstance(instr, str):
        instr = {"topic": instr}
    ir = _Reader(source, instr or {}, "instruction")
    ir.only("topic", "default")
    instruction_topic = ir.text("topic", None, allow_none=True)
    instruction_default = ir.text("default", None, allow_none=True)

    ent = root.sub("entities")
    ent.only("hands", "objects", "discover_objects")
    hands = _hands(ent, state)
    objects = _objects(ent, gap)
    discovery = _discovery(ent, gap) if "discover_objects" in ent.data else None
    ids = [h.id for h in hands] + [o.id for o in objects]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        ent.fail(f"entity id(s) {dup} appear more than once; give every hand and object its own id")

    span = root.data.get("span", "common")
    topics = [c.topic for c in cameras] + [s.topic for s in (*state, *action)]
    if span != "common" and span not in topics:
        root.fail(
            f"span {span!r} is neither 'common' nor one of the mapped camera/state/action topics {topics}"
        )
    return TopicMap(
        source,
        fps,
        span,
        cameras,
        state,
        action,
        instruction_topic,
        instruction_default,
        hands,
        objects,
        discovery,
        dataset_fps,
    )


def _camera(parent: _Reader, name: str, gap: float) -> CameraStream:
    if not re.fullmatch(r"[A-Za-z0-9_]+", name):
        parent.fail(
            f"camera name {name!r} must be letters, digits or _ (it becomes observation.images.{name})"
        )
    r = parent.sub(name)
    r.only("topic", "info", "frame_id", "max_gap_s", "T_world_camera")
    T = None
    if "T_world_camera" in r.data:
        T = (
            np.asarray(r.data["T_world_camera"], dtype=np.float64)
            if _is_matrix(r.data["T_world_camera"])
            else None
        )
        if T is None or T.shape != (4, 4) or not np.all(np.isfinite(T)):
            r.fail("T_world_camera must be a 4x4 list of numbers (row-major camera pose in world)")
    return CameraStream(
        name,
        r.text("topic"),
        r.text("info", None, allow_none=True),
        r.text("frame_id", None, allow_none=True),
        r.num("max_gap_s", gap),
        T,
    )


def _is_matrix(v: Any) -> bool:
    return isinstance(v, list) and all(
        isinstance(row, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in row)
        for row in v
    )


def _streams(r: _Reader, default_gap: float, default_interp: str) -> tuple[Stream, ...]:
    r.only("poses", "joints", "max_gap_s", "interpolation")
    gap = r.num("max_gap_s", default_gap)
    interp = r.choice("interpolation", ("linear", "hold"), default_interp)
    out: list[Stream] = []
    poses = r.sub("poses")
    poses.only(*ARMS)
    for arm in ARMS:
        if arm in poses.data:
            p = poses.sub(arm)
            p.only("topic", "frame_id", "position_unit", "max_gap_s", "interpolation")
            out.append(
                PoseStream(
                    arm,
                    p.text("topic"),
                    p.text("frame_id", None, allow_none=True),
                    POSITION_UNITS[p.choice("position_unit", POSITION_UNITS, "m")],
                    p.num("max_gap_s", gap),
                    p.choice("interpolation", ("linear", "hold"), interp),
                )
            )
    joints = r.data.get("joints", [])
    if not isinstance(joints, list):
        r.fail("joints must be a list of {topic, slots} mappings")
    for k, item in enumerate(joints):
        out.append(_joint_stream(_Reader(r.source, item, f"{r.where}.joints[{k}]"), gap, interp))

    slots = [s for st in out for s in st.slots]
    dup = sorted({s for s in slots if slots.count(s) > 1})
    if dup:
        r.fail(f"slot(s) {dup} are fed by more than one stream; map each slot once")
    missing = [s for s in DUAL_ARM_NAMES if s not in slots]
    if missing:
        r.fail(
            f"slot(s) {missing} are not mapped; the 14-D layout needs poses for left and right and a joint "
            "for "
            "each gripper"
        )
    return tuple(out)


def _joint_stream(r: _Reader, gap: float, interp: str) -> JointStream:
    r.only("topic", "slots", "unit", "range", "max_gap_s", "interpolation")
    topic = r.text("topic")
    slots = r.sub("slots")
    if not slots.data:
        r.fail("slots must map 14-D slot names to JointState names, e.g. {left_gripper: left_gripper}")
    unit = str(r.data.get("unit", "1"))
    rng = r.data.get("range")
    out = []
    for slot, joint in slots.data.items():
        if slot not in DUAL_ARM_NAMES:
            slots.fail(f"{slot!r} is not a 14-D slot; use one of {DUAL_ARM_NAMES}")
        if not isinstance(joint, str) or not joint:
            slots.fail(f"{slot}: the JointState name must be a non-empty string, got {joint!r}")
        field = slot.split("_", 1)[1]
        scale, offset = 1.0, 0.0
        if field == "gripper":
            if unit != "1":
                r.fail(
                    f"unit {unit!r} does not apply to gripper slot {slot}; give range: [closed, open] instead"
                )
            if rng is not None:
                if (
                    not isinstance(rng, list)
                    or len(rng) != 2
                    or not all(isinstance(x, (int, float)) for x in rng)
                    or rng[0] == rng[1]
                ):
                    r.fail(f"range must be [closed, open] raw values that differ, got {rng!r}")
                scale = 1.0 / (rng[1] - rng[0])
                offset = -rng[0] * scale
        else:
            units = POSITION_UNITS if field in ("x", "y", "z") else ANGLE_UNITS
            if unit not in units:
                r.fail(f"unit {unit!r} does not fit slot {slot}; use one of {list(units)}")
            scale = units[unit]
        out.append(JointSlot(slot, joint, scale, offset))
    return JointStream(
        topic, tuple(out), r.num("max_gap_s", gap), r.choice("interpolation", ("linear", "hold"), interp)
    )


def _hands(ent: _Reader, state: tuple[Stream, ...]) -> tuple[HandEntity, ...]:
    raw = ent.data.get("hands")
    if raw is None:
        raw = [{"id": f"{arm}_gripper", "arm": arm, "label": "gripper"} for arm in ARMS]
    if not isinstance(raw, list) or not raw:
        ent.fail("hands must be a non-empty list of {id, arm, label}")
    out = []
    for k, item in enumerate(raw):
        h = _Reader(ent.source, item, f"entities.hands[{k}]")
        h.only("id", "arm", "label")
        out.append(HandEntity(h.text("id"), h.choice("arm", ARMS, "left"), h.text("label", "gripper")))
    arms = [h.arm for h in out]
    if len(set(arms)) != len(arms):
        ent.fail(f"hands {arms}: one hand per arm; the end effector of each arm plays its hand")
    return tuple(out)


def _objects(ent: _Reader, gap: float) -> tuple[ObjectStream, ...]:
    raw = ent.data.get("objects", [])
    if not isinstance(raw, list):
        ent.fail("objects must be a list of {id, label, topic}")
    out = []
    for k, item in enumerate(raw):
        o = _Reader(ent.source, item, f"entities.objects[{k}]")
        o.only("id", "label", "topic", "frame_id", "position_unit", "max_gap_s")
        oid = o.text("id")
        out.append(
            ObjectStream(
                oid,
                o.text("label", oid),
                o.text("topic"),
                o.text("frame_id", None, allow_none=True),
                POSITION_UNITS[o.choice("position_unit", POSITION_UNITS, "m")],
                o.num("max_gap_s", gap),
            )
        )
    return tuple(out)


def _discovery(ent: _Reader, gap: float) -> ObjectDiscovery:
    d = ent.sub("discover_objects")
    d.only("topic", "frame_id", "position_unit", "max_gap_s", "labels")
    pattern = d.text("topic")
    if pattern.count("{id}") != 1:
        d.fail(f"topic {pattern!r} needs exactly one {{id}} placeholder, e.g. /objects/{{id}}/pose")
    labels = d.data.get("labels", {}) or {}
    if not isinstance(labels, dict) or not all(isinstance(v, str) for v in labels.values()):
        d.fail("labels must map object ids to label strings")
    return ObjectDiscovery(
        pattern,
        d.text("frame_id", None, allow_none=True),
        POSITION_UNITS[d.choice("position_unit", POSITION_UNITS, "m")],
        d.num("max_gap_s", gap),
        {str(k): v for k, v in labels.items()},
    )
