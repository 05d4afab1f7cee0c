"""Dual-arm robot trials: a ROS 2 bag plus a topic map -> `SourceEpisode` (kind "trial").

One streaming pass collects timestamps and the small numeric streams (poses, joints), and keeps the compressed
camera messages (up to `KEEP_COMPRESSED_BYTES`); `BagFrames` decodes a camera's images from those, or reads
them from the bag again (raw images, or a bag over the cap). Times are header stamps (sensor
time); a stream whose header stamps are all zero falls back to log time and is listed in
`metadata["log_time_topics"]`. A stream's messages are put in stamp order when their stamps step back by at most
`stamp_tolerance_s` (see `stamps`; what was reordered is listed in `metadata["stamp_order"]`); further back is
refused.

Alignment (see `alignment`): the episode grid is frame_index / fps from the span start. Cameras take the
nearest image; state poses take linear positions and slerped orientations (-> roll pitch yaw, extrinsic xyz);
state joints (grippers) are linear; action streams hold the last command (targets come at ~5 Hz). A gap over
the stream's `max_gap_s` is an error for cameras, state and action, and masks the frames of an object pose
stream (an object pose with NaN is a lost track: that sample is dropped, and the gap rule masks its frames).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gfvla_conversion.common.episode import DUAL_ARM_NAMES, CameraCalibration, SourceEpisode, StreamAlignment
from gfvla_conversion.common.errors import ConversionError
from gfvla_conversion.readers import alignment, extrinsics, timebase
from gfvla_conversion.readers.bags import (
    COMPRESSED_IMAGE,
    IMAGE_TYPES,
    Bag,
    BagFrames,
    BagMessage,
    decode_image,
    open_bag,
)
from gfvla_conversion.readers.stamps import DEFAULT_STAMP_TOLERANCE_S, StampOrder, StepBack, stamp_order
from gfvla_conversion.readers.topic_map import (
    JointStream,
    ObjectStream,
    PoseStream,
    Stream,
    TopicMap,
    load_topic_map,
)
from gfvla_data.tracks import Entity, check_plausible, make_tracks

log = logging.getLogger(__name__)

POSE = ("geometry_msgs/msg/PoseStamped",)
JOINTS = ("sensor_msgs/msg/JointState",)
INFO = ("sensor_msgs/msg/CameraInfo",)
STRING = ("std_msgs/msg/String",)
TRIAL_METADATA = "gfvla_trial"
# The compressed camera messages the first pass keeps for the writer, all cameras of a bag together (JPEG at
# 640x480 is about 50 kB a frame: 256 MiB hold 40 s of two cameras at 30 fps); a bag with more, or with raw
# images, has its camera messages read from the bag again when the writer decodes them.
KEEP_COMPRESSED_BYTES = 256 << 20


@dataclass
class _Samples:
    """What one pass keeps of a topic: stamps and, for numeric streams, the values."""

    topic: str
    type: str
    header_ns: list[int] = field(default_factory=list)
    log_ns: list[int] = field(default_factory=list)
    rows: list[list[float]] = field(default_factory=list)  # pose: x y z qx qy qz qw; joints: wanted names
    frame_ids: dict[str, int] = field(default_factory=dict)  # frame_id -> first message index
    first: object = None  # first decoded message (camera_info, instruction) or first image (H, W)
    # compressed camera messages (file, decoded message) in log-time order, kept from this pass for the writer
    images: list | None = field(default_factory=list)
    messages: list = field(default_factory=list)  # every decoded message of a static-transform topic
    times_s: np.ndarray | None = None  # chosen stamps, s from the episode base
    used_log_time: bool = False
    # Set when the messages were put in stamp order: sample k above is message `order.keep[k]` of the topic in
    # log-time order (`images` and `frame_ids` stay in log-time order).
    order: StampOrder | None = None

    def message_index(self, k: int) -> int:
        """The topic's message index in log-time order of sample `k` (as the user's tools count them)."""
        return int(self.order.keep[k]) if self.order is not None else k


def read_trial(
    path: str | Path,
    topic_map: TopicMap | str | Path,
    dataset_fps: float | None = None,
    stamp_tolerance_s: float = DEFAULT_STAMP_TOLERANCE_S,
) -> SourceEpisode:
    """Read one trial bag (a .mcap file or a rosbag2 folder) into a `SourceEpisode` on the map's fps grid, or,
    with `dataset_fps` (default: the map's `dataset_fps`) below the map's fps, at the command instants (see
    `gfvla_conversion.readers.timebase`): tracks on the fps grid for the engine, everything else at dataset_fps.
    A stream whose header stamps step back by at most `stamp_tolerance_s` is put in stamp order (`stamps`)."""
    tm = topic_map if isinstance(topic_map, TopicMap) else load_topic_map(topic_map)
    bag = open_bag(path)
    src = str(bag.path)
    stride = timebase.trials_time_base(tm, dataset_fps, f"{src} ({tm.source})").stride
    topics = check_bag_topics(bag, tm)
    channels, objects = topics.channels, topics.objects
    samples = _collect(bag, tm, topics.kinds, channels)
    for s in samples.values():
        _choose_times(src, s, stamp_tolerance_s)

    t0_ns, t1_ns, ref = _span(src, tm, samples)
    out_fps = tm.fps / stride
    if stride > 1:  # frames at the command instants: the grid's phase is the first command's
        t0_ns = _first_command_ns(src, tm, samples, t0_ns, t1_ns, out_fps)
    for s in samples.values():
        s.times_s = (
            np.asarray(s.header_ns if not s.used_log_time else s.log_ns, dtype=np.int64) - t0_ns
        ) / 1e9
    grid = alignment.frame_grid((t1_ns - t0_ns) / 1e9, tm.fps)
    if (t1_ns - t0_ns) / 1e9 < 1.0 / tm.fps:
        raise ConversionError(
            f"{src}: episode spans {(t1_ns - t0_ns) / 1e9:.3f} s ({_span_name(tm)}), too short "
            f"for one frame at {tm.fps:g} fps; record longer or drop this bag"
        )
    ref_t0 = float(samples[ref].times_s[0])
    report: list[StreamAlignment] = []

    def note(topic: str, method: str, a: alignment.Aligned) -> None:
        s = samples[topic]
        report.append(
            StreamAlignment(topic, method, float(s.times_s[0]) - ref_t0, a.worst_dt_s, len(s.times_s))
        )

    state = _vector(src, tm, tm.state, samples, grid, note)
    frames = grid[::stride]  # the dataset's frame instants
    # At the control rate, a command stamped up to half a frame after frame k's instant is command k.
    action = _vector(src, tm, tm.action, samples, frames, note, lead_s=0.5 / out_fps if stride > 1 else 0.0)

    cameras, calibration = {}, {}
    for cam in tm.cameras:
        s = samples[cam.topic]
        a = alignment.nearest(s.times_s, frames, cam.max_gap_s)
        _require(src, tm, s, a, frames, cam.max_gap_s)
        note(cam.topic, "nearest", a)
        h, w = s.first
        messages = s.order.keep[a.values] if s.order is not None else a.values  # log-time indices
        cameras[cam.name] = BagFrames(bag, cam.topic, messages, h, w, kept=s.images)
        if cam.info_topic and cam.info_topic in samples:
            calibration[cam.name] = _calibration(
                src, cam, samples[cam.info_topic], _world_frame(tm, samples), _static_transforms(samples)
            )
        elif cam.info_topic:
            log.warning("%s: no %s; camera %s has no calibration", src, cam.info_topic, cam.name)

    tracks, rate = _tracks(src, tm, objects, samples, grid, state, note)
    metadata = _metadata(bag)
    metadata["topic_map"] = tm.source
    metadata["log_time_topics"] = sorted(t for t, s in samples.items() if s.used_log_time)
    metadata["objects_absent"] = [o.id for o in objects if o.topic not in samples]
    reordered = {t: s.order.to_dict(stamp_tolerance_s) for t, s in sorted(samples.items()) if s.order}
    if reordered:  # only then: an episode from a bag in stamp order keeps its provenance as it was
        metadata["stamp_order"] = reordered
    n_out = len(frames)
    if stride > 1:
        metadata["time_base"] = timebase.TimeBase(
            dataset_fps=out_fps,
            analysis_fps=tm.fps,
            frames_at="commands",
            anchor_topic=tm.action[0].topic,
            action_lead_s=0.5 / out_fps,
        ).to_dict()
    return SourceEpisode(
        source=bag.path,
        source_sha256=bag.sha256(),
        kind="trial",
        fps=out_fps,
        timestamps=np.arange(n_out, dtype=np.float64) / out_fps if stride > 1 else grid.copy(),
        instruction=_instruction(src, tm, samples, metadata),
        tracks=tracks,
        state=state[::stride],
        action=action,
        cameras=cameras,
        calibration=calibration,
        perception="poses",
        alignment=report,
        detection_rate=rate,
        metadata=metadata,
        analysis_frames=np.arange(n_out, dtype=np.int64) * stride if stride > 1 else None,
    )


# ---- topics
# ------------------------------------------------------------------------------------------------------------


@dataclass
class BagTopics:
    """What a bag holds of a topic map, checked before any message is decoded."""

    channels: dict[str, str]  # topic -> message type, every topic of the bag
    objects: list[ObjectStream]  # the map's objects and those discovered in the bag
    kinds: dict[str, tuple[str, ...]]  # mapped topic -> accepted message types

    def entities(self, tm: TopicMap) -> list[tuple[str, str, str]]:
        """(name, kind, label) of the hands and objects an episode of this bag holds, in roster order."""
        return [(h.id, "hand", h.label) for h in tm.hands] + [(o.id, "object", o.label) for o in self.objects]


def check_bag_topics(bag: Bag, tm: TopicMap) -> BagTopics:
    """The bag's topics against the map: some wanted topic present, every required one present, every mapped
    one of a type its role accepts (ConversionError naming the bag otherwise)."""
    src = str(bag.path)
    channels = bag.channels()
    objects = _resolve_objects(tm, channels)
    _check_topics(src, tm, channels, objects)
    kinds = _topic_kinds(tm, objects, channels)
    check_types(src, tm, kinds, channels)
    return BagTopics(channels, objects, kinds)


def _resolve_objects(tm: TopicMap, channels: dict[str, str]) -> list[ObjectStream]:
    objects = list(tm.objects)
    if tm.discover_objects:
        known = {o.id for o in objects} | {h.id for h in tm.hands}
        found = sorted({i for t in channels if (i := tm.discover_objects.match(t)) is not None} - known)
        objects += [tm.discover_objects.stream(i) for i in found]
    return objects


def _check_topics(src: str, tm: TopicMap, channels: dict[str, str], objects: list[ObjectStream]) -> None:
    wanted = tm.wanted_topics()
    present = [t for t in wanted if t in channels] + [o.topic for o in objects if o.topic in channels]
    have = ", ".join(f"{t} ({ty})" for t, ty in sorted(channels.items())) or "no topics"
    if not present:
        raise ConversionError(
            f"{src}: holds none of the topics the topic map {tm.source} wants "
            f"({', '.join(wanted)}); the bag has {have}; pass the topic map written for this "
            "robot or edit its topics"
        )
    missing = [t for t in tm.required_topics() if t not in channels]
    if missing:
        raise ConversionError(
            f"{src}: lacks required topic(s) {', '.join(dict.fromkeys(missing))} of topic map "
            f"{tm.source}; the bag has {have}; record them or fix the topic names in the map"
        )


def _topic_kinds(
    tm: TopicMap, objects: list[ObjectStream], channels: dict[str, str]
) -> dict[str, tuple[str, ...]]:
    """topic -> accepted message types, for every mapped topic the bag holds."""
    kinds: dict[str, tuple[str, ...]] = {}

    def want(topic: str | None, types: tuple[str, ...]) -> None:
        if topic and topic in channels:
            kinds[topic] = tuple(t for t in kinds.get(topic, types) if t in types) or ("<conflicting roles>",)

    for cam in tm.cameras:
        want(cam.topic, IMAGE_TYPES)
        want(cam.info_topic, INFO)
    for st in (*tm.state, *tm.action):
        want(st.topic, POSE if isinstance(st, PoseStream) else JOINTS)
    for o in objects:
        want(o.topic, POSE)
    want(tm.instruction_topic, STRING)
    if channels.get(extrinsics.TF_STATIC_TOPIC) in extrinsics.TF_TYPES:  # optional: camera extrinsics
        want(extrinsics.TF_STATIC_TOPIC, extrinsics.TF_TYPES)
    return kinds


def check_types(src: str, tm: TopicMap, kinds: dict[str, tuple[str, ...]], channels: dict[str, str]) -> None:
    """Every mapped topic the bag holds has a message type its role accepts."""
    for topic, types in kinds.items():
        if channels[topic] not in types:
            raise ConversionError(
                f"{src}: {topic} is {channels[topic]}, but the topic map {tm.source} maps it as "
                f"{' or '.join(types)}; map that topic to a matching feature or fix the topic name"
            )


def _collect(
    bag: Bag, tm: TopicMap, kinds: dict[str, tuple[str, ...]], channels: dict[str, str]
) -> dict[str, _Samples]:
    joint_names: dict[str, list[str]] = {}
    for st in (*tm.state, *tm.action):
        if isinstance(st, JointStream):
            names = joint_names.setdefault(st.topic, [])
            names += [j.joint for j in st.joints if j.joint not in names]
    samples = {t: _Samples(t, channels[t]) for t in kinds}
    kept_bytes = 0
    for m in bag.messages(kinds):
        s = samples[m.topic]
        k = len(s.log_ns)
        if s.type in extrinsics.TF_TYPES:
            s.messages.append(m.decode())
            continue  # static: no time to align
        if s.type in INFO + STRING:
            if s.first is None:
                s.first = m.decode()
            if s.type in STRING:
                continue  # an instruction's time is not aligned
        msg = m.decode()
        stamp = msg.header.stamp
        s.header_ns.append(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec))
        s.log_ns.append(m.log_time_ns)
        s.frame_ids.setdefault(msg.header.frame_id, k)
        if s.type in POSE:
            p, q = msg.pose.position, msg.pose.orientation
            s.rows.append([p.x, p.y, p.z, q.x, q.y, q.z, q.w])
        elif s.type in JOINTS:
            s.rows.append(_joint_row(m, msg, joint_names[m.topic], k))
        elif s.type in IMAGE_TYPES:
            if s.first is None:
                s.first = decode_image(msg, s.type, f"{m.file}: {m.topic} message 0").shape[:2]
            if s.images is not None:
                kept_bytes += len(msg.data)
                if s.type == COMPRESSED_IMAGE and kept_bytes <= KEEP_COMPRESSED_BYTES:
                    s.images.append((m.file, msg))
                else:  # raw images, or more than the cap: the writer reads them from the bag again
                    for other in samples.values():
                        other.images = None
    return samples


def _joint_row(m: BagMessage, msg: object, names: list[str], k: int) -> list[float]:
    have = list(msg.name)
    pos = list(msg.position)
    row = []
    for n in names:
        if n not in have or have.index(n) >= len(pos):
            raise ConversionError(
                f"{m.file}: {m.topic} message {k} has no position for joint {n!r} (names {have}); "
                "fix the joint name under slots in the topic map"
            )
        row.append(pos[have.index(n)])
    return row


def _choose_times(src: str, s: _Samples, tolerance_s: float) -> None:
    if s.type in STRING + INFO + extrinsics.TF_TYPES:
        return  # not aligned: only the first message is used
    zero = sum(1 for t in s.header_ns if t == 0)
    if s.header_ns and zero == len(s.header_ns):
        s.used_log_time = True
        log.warning("%s: %s has no header stamps; using log time", src, s.topic)
    elif zero:
        raise ConversionError(
            f"{src}: {s.topic}: {zero} of {len(s.header_ns)} header stamps are zero while the "
            "others are set; fix the publisher's stamps (sensor time) and re-record"
        )
    times = np.asarray(s.log_ns if s.used_log_time else s.header_ns, dtype=np.int64)
    order = stamp_order(times, tolerance_s)
    if isinstance(order, StepBack):
        which = "log" if s.used_log_time else "header"
        i, j = order.index, order.ahead
        reset = " (a clock reset?)" if order.step_back_s >= 1.0 else ""
        raise ConversionError(
            f"{src}: {s.topic}: {which} stamp of message {i} ({times[i] / 1e9:.6f} s) is not after "
            f"message {j} ({times[j] / 1e9:.6f} s) but {order.step_back_s:.6f} s before it{reset}, beyond "
            f"the stamp tolerance of {tolerance_s:g} s: fix the publisher's clock, pass a larger "
            "--stamp-tolerance if its messages are logged that far out of order, or drop the bag"
        )
    if not order.changed:
        return
    keep = order.keep
    s.order = order
    s.header_ns = [s.header_ns[k] for k in keep]
    s.log_ns = [s.log_ns[k] for k in keep]
    if s.rows:
        s.rows = [s.rows[k] for k in keep]


def _first_command_ns(
    src: str, tm: TopicMap, samples: dict[str, _Samples], t0_ns: int, t1_ns: int, out_fps: float
) -> int:
    """Stamp of the first command of the first action stream inside the episode span (half a frame early is
    inside: the streams' clocks differ by tens of ms)."""
    s = samples[tm.action[0].topic]
    ts = np.asarray(s.log_ns if s.used_log_time else s.header_ns, dtype=np.int64)
    inside = ts[(ts >= t0_ns - int(0.5e9 / out_fps)) & (ts <= t1_ns)]
    if len(inside) == 0:
        raise ConversionError(
            f"{src}: {s.topic} has no command inside the episode span; the dataset's frames at "
            f"{out_fps:g} fps are the command instants: record the commands or convert with "
            f"--fps {tm.fps:g}"
        )
    return int(inside[0])


def _span_name(tm: TopicMap) -> str:
    return "overlap of the required streams" if tm.span == "common" else f"span stream {tm.span}"


def _span(src: str, tm: TopicMap, samples: dict[str, _Samples]) -> tuple[int, int, str]:
    """Episode start/end (ns, on the chosen clocks) and the reference topic for offsets."""

    def stamps(topic: str) -> np.ndarray:
        s = samples[topic]
        return np.asarray(s.log_ns if s.used_log_time else s.header_ns, dtype=np.int64)

    for topic in tm.required_topics():
        if len(stamps(topic)) == 0:
            raise ConversionError(
                f"{src}: {topic} has no messages, the episode is empty; drop this bag or record that stream"
            )
    if tm.span != "common":
        t = stamps(tm.span)
        return int(t[0]), int(t[-1]), tm.span
    # Held command streams stay valid after their last sample: they do not cut the episode's end.
    held = {s.topic for s in tm.action if s.interpolation == "hold"}
    topics = [t for t in tm.required_topics() if t not in held] or tm.required_topics()
    t0 = max(int(stamps(t)[0]) for t in topics)
    t1 = min(int(stamps(t)[-1]) for t in topics)
    if t1 < t0:
        raise ConversionError(
            f"{src}: the required streams do not overlap in time (latest start {t0 / 1e9:.3f} s "
            f"after earliest end {t1 / 1e9:.3f} s); drop this bag or set span: to one stream"
        )
    return t0, t1, tm.required_topics()[0]


# ---- alignment
# ------------------------------------------------------------------------------------------------------------


def _require(
    src: str, tm: TopicMap, s: _Samples, a: alignment.Aligned, grid: np.ndarray, max_gap: float
) -> None:
    if a.ok.all():
        return
    i = int(np.flatnonzero(~a.ok)[0])
    t = s.times_s
    if len(t) == 0:
        raise ConversionError(f"{src}: {s.topic} has no samples; record it or remove it from {tm.source}")
    j = int(np.searchsorted(t, grid[i]))
    around = (
        f"between samples at {t[j - 1]:.3f} and {t[j]:.3f} s"
        if 0 < j < len(t)
        else f"{'before its first' if j == 0 else 'after its last'} sample at {t[min(j, len(t) - 1)]:.3f} s"
    )
    raise ConversionError(
        f"{src}: {s.topic} has a gap over max_gap_s {max_gap:g} at frame {i} (t={grid[i]:.3f} s "
        f"from the episode start, "
        f"{around}); raise max_gap_s for this stream in {tm.source} or drop the bag"
    )


def _vector(
    src: str,
    tm: TopicMap,
    streams: tuple[Stream, ...],
    samples: dict[str, _Samples],
    grid: np.ndarray,
    note,
    lead_s: float = 0.0,
) -> np.ndarray:
    """The 14-D state or action on the grid (`lead_s`: see `alignment.hold`)."""
    out = np.full((len(grid), len(DUAL_ARM_NAMES)), np.nan)
    for st in streams:
        s = samples[st.topic]
        rows = np.asarray(s.rows, dtype=np.float64).reshape(len(s.times_s), -1)
        if isinstance(st, PoseStream):
            _check_frame(src, tm, s, st.frame_id)
            _check_finite(src, s, rows, "pose")
            pos, quat = rows[:, :3] * st.position_scale, _unit_quats(src, s, rows[:, 3:])
            _check_metres(src, tm, s, pos)
            if st.interpolation == "hold":
                a_pos = alignment.hold(s.times_s, pos, grid, st.max_gap_s, lead_s)
                a_rot = alignment.hold(s.times_s, quat, grid, st.max_gap_s, lead_s)
                method = "hold"
            else:
                a_pos = alignment.linear(s.times_s, pos, grid, st.max_gap_s)
                a_rot = alignment.slerp(s.times_s, quat, grid, st.max_gap_s)
                method = "linear+slerp"
            _require(src, tm, s, a_pos, grid, st.max_gap_s)
            cols = [DUAL_ARM_NAMES.index(n) for n in st.slots]
            out[:, cols[:3]] = a_pos.values
            out[:, cols[3:]] = alignment.quat_to_rpy(a_rot.values)
            note(st.topic, method, a_pos)
        else:
            names = [j.joint for j in st.joints]
            wanted = _joint_names(tm, st.topic)
            raw = rows[:, [wanted.index(n) for n in names]]
            _check_finite(src, s, raw, "joint position")
            vals = raw * np.array([j.scale for j in st.joints]) + np.array([j.offset for j in st.joints])
            if st.interpolation == "hold":
                a = alignment.hold(s.times_s, vals, grid, st.max_gap_s, lead_s)
            else:
                a = alignment.linear(s.times_s, vals, grid, st.max_gap_s)
            _require(src, tm, s, a, grid, st.max_gap_s)
            out[:, [DUAL_ARM_NAMES.index(n) for n in st.slots]] = a.values
            note(st.topic, st.interpolation, a)
    return out.astype(np.float32)


def _joint_names(tm: TopicMap, topic: str) -> list[str]:
    names: list[str] = []
    for st in (*tm.state, *tm.action):
        if isinstance(st, JointStream) and st.topic == topic:
            names += [j.joint for j in st.joints if j.joint not in names]
    return names


def _check_frame(src: str, tm: TopicMap, s: _Samples, expected: str | None) -> None:
    if expected is None:
        return
    wrong = {f: k for f, k in s.frame_ids.items() if f != expected}
    if wrong:
        f, k = min(wrong.items(), key=lambda kv: kv[1])
        raise ConversionError(
            f"{src}: {s.topic} message {k} is in frame {f!r}, the topic map {tm.source} expects "
            f"{expected!r}; transform the poses to {expected!r} or set frame_id: {f} if that is "
            "the table frame"
        )


def _check_finite(src: str, s: _Samples, rows: np.ndarray, what: str) -> None:
    bad = ~np.all(np.isfinite(rows), axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ConversionError(
            f"{src}: {s.topic} message {s.message_index(k)} (t={s.times_s[k]:.3f} s) has a NaN/inf {what}; "
            "the robot's state must be finite: fix the publisher or cut the bag before it"
        )


MAX_PLAUSIBLE_POSITION_M = 20.0  # a table-top cell; beyond this the stream is not in metres


def _check_metres(src: str, tm: TopicMap, s: _Samples, pos: np.ndarray) -> None:
    far = np.abs(pos).max(axis=1) > MAX_PLAUSIBLE_POSITION_M
    if far.any():
        k = int(np.flatnonzero(far)[0])
        raise ConversionError(
            f"{src}: {s.topic} message {s.message_index(k)} is {np.abs(pos[k]).max():.1f} m from the origin; if "
            f"the stream is in millimetres set position_unit: mm for it in {tm.source}"
        )


def _unit_quats(src: str, s: _Samples, q: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(q, axis=1)
    bad = norm < 1e-6
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ConversionError(
            f"{src}: {s.topic} message {s.message_index(k)} has a zero quaternion; publish a valid orientation "
            "(identity is 0 0 0 1)"
        )
    return q / norm[:, None]


# ---- tracks, calibration, text
# ------------------------------------------------------------------------------------------------------------


def _tracks(
    src: str,
    tm: TopicMap,
    objects: list[ObjectStream],
    samples: dict[str, _Samples],
    grid: np.ndarray,
    state: np.ndarray,
    note,
):
    n = len(grid)
    entities = [Entity(h.id, "hand", h.label) for h in tm.hands] + [
        Entity(o.id, "object", o.label) for o in objects
    ]
    position = np.full((n, len(entities), 3), np.nan)
    orientation = np.full((n, len(entities), 3), np.nan)
    valid = np.zeros((n, len(entities)), dtype=bool)
    for j, h in enumerate(tm.hands):
        cols = [DUAL_ARM_NAMES.index(f"{h.arm}_{f}") for f in ("x", "y", "z", "roll", "pitch", "yaw")]
        position[:, j] = state[:, cols[:3]]
        orientation[:, j] = state[:, cols[3:]]
        valid[:, j] = True
    for k, o in enumerate(objects):
        j = len(tm.hands) + k
        s = samples.get(o.topic)
        if s is None or not s.rows:
            continue
        _check_frame(src, tm, s, o.frame_id)
        rows = np.asarray(s.rows, dtype=np.float64)
        keep = np.all(np.isfinite(rows), axis=1) & (np.linalg.norm(rows[:, 3:], axis=1) > 1e-6)
        if keep.sum() == 0:
            continue
        ts = s.times_s[keep]
        a_pos = alignment.linear(ts, rows[keep, :3] * o.position_scale, grid, o.max_gap_s)
        a_rot = alignment.slerp(ts, rows[keep, 3:], grid, o.max_gap_s)
        ok = a_pos.ok
        position[ok, j] = a_pos.values[ok]
        orientation[ok, j] = alignment.quat_to_rpy(a_rot.values[ok]) if ok.any() else orientation[ok, j]
        valid[:, j] = ok
        note(o.topic, "linear+slerp", a_pos)
    tracks = make_tracks(entities, position, tm.fps, orientation=orientation, valid=valid, t0=0.0, source=src)
    check_plausible(tracks)
    rate = {e.name: float(valid[:, j].mean()) for j, e in enumerate(entities)}
    return tracks, rate


def _world_frame(tm: TopicMap, samples: dict[str, _Samples]) -> str | None:
    """The world frame's name: the frame the state poses are in (as mapped, else as recorded)."""
    for st in tm.state:
        if isinstance(st, PoseStream):
            if st.frame_id:
                return st.frame_id
            s = samples.get(st.topic)
            if s is not None and s.frame_ids:
                return min(s.frame_ids.items(), key=lambda kv: kv[1])[0]
    return None


def _static_transforms(samples: dict[str, _Samples]) -> list[extrinsics.StaticTransform]:
    s = samples.get(extrinsics.TF_STATIC_TOPIC)
    return extrinsics.from_messages(s.messages) if s is not None else []


def _calibration(
    src: str, cam, s: _Samples, world_frame: str | None, static: list[extrinsics.StaticTransform]
) -> CameraCalibration:
    info = s.first
    if cam.frame_id is not None and info.header.frame_id != cam.frame_id:
        raise ConversionError(
            f"{src}: {s.topic} is in frame {info.header.frame_id!r}, the topic map expects "
            f"{cam.frame_id!r}; fix frame_id for camera {cam.name} in the topic map"
        )
    k = [float(x) for x in info.k]
    if len(k) != 9 or k[0] <= 0 or k[4] <= 0:
        raise ConversionError(
            f"{src}: {s.topic} has no valid intrinsics (k = {k}); calibrate the camera or "
            "remove info: from the topic map"
        )
    # Extrinsics: the topic map's, else the static transform tree's, else unknown (CameraInfo has none).
    T, how = None, "unknown"
    if cam.T_world_camera is not None:
        T, how = cam.T_world_camera.copy(), "topic map"
    elif static and world_frame:
        T = extrinsics.lookup(static, world_frame, info.header.frame_id or (cam.frame_id or ""))
        how = extrinsics.TF_STATIC_TOPIC if T is not None else "unknown"
    return CameraCalibration(
        width=int(info.width),
        height=int(info.height),
        fx=k[0],
        fy=k[4],
        cx=k[2],
        cy=k[5],
        distortion=tuple(float(x) for x in info.d) or (0.0,) * 5,
        T_world_camera=T,
        extrinsics=how,
    )


def _instruction(src: str, tm: TopicMap, samples: dict[str, _Samples], metadata: dict) -> str:
    s = samples.get(tm.instruction_topic) if tm.instruction_topic else None
    if s is not None and s.first is not None and str(s.first.data).strip():
        return str(s.first.data).strip()
    if tm.instruction_default:
        return tm.instruction_default
    if isinstance(metadata.get("task"), str) and metadata["task"]:
        return metadata["task"]
    raise ConversionError(
        f"{src}: no instruction ({tm.instruction_topic or 'no instruction topic mapped'}, no "
        f"'task' metadata); publish one or set instruction.default in {tm.source}"
    )


def _metadata(bag: Bag) -> dict:
    """The `gfvla_trial` record, with its JSON and boolean fields parsed."""
    rec = bag.metadata().get(TRIAL_METADATA)
    if rec is None:
        return {}
    out: dict = dict(rec)
    if "success" in out:
        v = str(out["success"]).strip().lower()
        if v not in ("true", "false"):
            raise ConversionError(
                f"{bag.path}: {TRIAL_METADATA} success is {out['success']!r}; write 'true' or 'false'"
            )
        out["success"] = v == "true"
    if "seed" in out:
        try:
            out["seed"] = int(out["seed"])
        except ValueError:
            raise ConversionError(
                f"{bag.path}: {TRIAL_METADATA} seed {out['seed']!r} is not an integer"
            ) from None
    for key in ("events", "pose_error_6d"):
        if key in out:
            try:
                out[key] = json.loads(out[key])
            except json.JSONDecodeError as exc:
                raise ConversionError(
                    f"{bag.path}: {TRIAL_METADATA} {key} is not valid JSON ({exc.msg} at "
                    f"char {exc.pos}); rewrite the metadata record"
                ) from None
    return out
