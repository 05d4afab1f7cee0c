"""The online engine: scene graphs decided while the demonstration (or the robot) is still acting.

Two doors onto one set of rules (`gfvla_data.online_rules`):

* `label_online(tracks, config)`: every frame of a recording at once, each decided from the samples up to it
  (and at most `config.lookahead_frames` after it); what `analyze` runs with `config.online`;
* `OnlineEngine`: a stream. `push(position, valid)` takes one frame and returns the frame whose graph is now
  final (that frame itself with no lookahead, the one `lookahead_frames` before it otherwise) as an
  `OnlineFrame`, in constant time and memory per frame; `finish()` returns the frames still pending at the end.

Both give the same labels and edge MI frame for frame (`tests/engine/test_online.py`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gfvla_data.config import EngineConfig
from gfvla_data.errors import GfvlaError
from gfvla_data.features import AXES_3D, AXES_PLANAR, smoothed_positions
from gfvla_data.graphs import frame_graph
from gfvla_data.interactions import FrameLabels
from gfvla_data.online_rules import OnlineState, label_frames, online_step, parameters, write_frame
from gfvla_data.scene_graph import SceneGraph
from gfvla_data.streaming import StreamSignals
from gfvla_data.tracks import Entity, Tracks


def _check(config: EngineConfig) -> None:
    config.validate()
    if not config.online:
        raise GfvlaError("the online engine needs a config with online: true (and window_mode: causal)")


def label_online(tracks: Tracks, config: EngineConfig) -> FrameLabels:
    """Every frame's relations as the online engine decides them (see the module docstring)."""
    _check(config)
    a_count = len(AXES_PLANAR if config.planar else AXES_3D)
    raw = np.array(tracks.position[:, :, :a_count], dtype=np.float64)
    raw[~tracks.valid] = np.nan
    raw[~np.all(np.isfinite(raw), axis=2)] = np.nan
    sm = np.ascontiguousarray(smoothed_positions(tracks, config))
    hands = np.array(tracks.hands, dtype=np.int64)
    objs = np.array(tracks.objects, dtype=np.int64)
    t_count, h_count = tracks.num_frames, len(hands)
    ho_rel = np.zeros((t_count, h_count), dtype=np.int8)
    ho_obj = np.full((t_count, h_count), -1, dtype=np.int16)
    oo_rel = np.zeros((t_count, h_count), dtype=np.int8)
    oo_obj = np.full((t_count, h_count), -1, dtype=np.int16)
    fp, ip = parameters(config, tracks.fps)
    state = OnlineState.new(raw.shape[1], a_count, h_count, len(objs))
    if t_count:
        label_frames(raw, sm, hands, objs, fp, ip, *state.arrays(), ho_rel, ho_obj, oo_rel, oo_obj)
    return FrameLabels(
        hands=list(tracks.hands),
        objects=list(tracks.objects),
        ho_relation=ho_rel,
        ho_object=ho_obj,
        oo_relation=oo_rel,
        oo_object=oo_obj,
    )


@dataclass(frozen=True)
class OnlineFrame:
    """One frame's final relations, as the stream gives it. Object slots index `OnlineEngine.objects`."""

    frame_index: int
    timestamp: float
    pose: np.ndarray  # (E, 6) x y z roll pitch yaw
    valid: np.ndarray  # (E,) bool
    ho_relation: np.ndarray  # (H,) NONE | COUPLED_MOTION | DOCKED
    ho_object: np.ndarray  # (H,) slot, -1 = none
    oo_relation: np.ndarray  # (H,) NONE | E_OO | T_OO
    oo_object: np.ndarray  # (H,) slot of the background object, -1 = none
    ho_mi: np.ndarray  # (H, O) windowed hand-object MI, nats


class OnlineEngine:
    """The online engine on a stream of frames of a fixed set of entities (hands and objects)."""

    def __init__(self, entities: Sequence[Entity], fps: float, config: EngineConfig):
        _check(config)
        if not fps > 0:
            raise GfvlaError(f"fps={fps!r} must be positive")
        self.entities = tuple(entities)
        self.fps = float(fps)
        self.config = config
        self.hands = [i for i, e in enumerate(self.entities) if e.kind == "hand"]
        self.objects = [i for i, e in enumerate(self.entities) if e.kind == "object"]
        self._names = [e.name for e in self.entities]
        self._axes = len(AXES_PLANAR if config.planar else AXES_3D)
        e_count = len(self.entities)
        self._signals = StreamSignals(self.hands, self.objects, e_count, self._axes, fps, config)
        self._fp, self._ip = parameters(config, fps)
        self._hands = np.array(self.hands, dtype=np.int64)
        self._objs = np.array(self.objects, dtype=np.int64)
        self._state = OnlineState.new(e_count, self._axes, len(self.hands), len(self.objects))
        self._out = np.zeros((len(self.hands), 5), dtype=np.int64)
        n = config.lookahead_frames + 1  # the frames not yet final, as a ring
        h_count = len(self.hands)
        self._ho_rel = np.zeros((n, h_count), dtype=np.int8)
        self._ho_obj = np.full((n, h_count), -1, dtype=np.int16)
        self._oo_rel = np.zeros((n, h_count), dtype=np.int8)
        self._oo_obj = np.full((n, h_count), -1, dtype=np.int16)
        self._pending: deque[tuple[int, float, np.ndarray, np.ndarray, np.ndarray]] = deque()
        self._t = 0

    def push(
        self,
        position: np.ndarray,
        orientation: np.ndarray | None = None,
        valid: np.ndarray | None = None,
        frame_index: int | None = None,
        timestamp: float | None = None,
    ) -> OnlineFrame | None:
        """One frame: position (E, 3) metres, orientation (E, 3) rad (optional), valid (E,) (optional; NaN
        positions count as masked). Returns the frame that became final, or None while the first
        `lookahead_frames` frames are pending."""
        e_count = len(self.entities)
        pos = np.asarray(position, dtype=np.float64)
        if pos.shape != (e_count, 3):
            raise GfvlaError(
                f"push: position has shape {pos.shape}; expected ({e_count}, 3), one row per entity"
            )
        ok = np.all(np.isfinite(pos), axis=1)
        if valid is not None:
            ok &= np.asarray(valid, dtype=bool)
        rot = np.zeros((e_count, 3)) if orientation is None else np.asarray(orientation, dtype=np.float64)
        raw = np.where(ok[:, None], pos[:, : self._axes], np.nan)
        sm, mi = self._signals.push(raw)
        t = self._t
        online_step(t, raw, sm, self._hands, self._objs, self._fp, self._ip, *self._state.arrays(), self._out)
        write_frame(t, self._out, self._ho_rel, self._ho_obj, self._oo_rel, self._oo_obj)
        index = t if frame_index is None else int(frame_index)
        stamp = t / self.fps if timestamp is None else float(timestamp)
        self._pending.append((index, stamp, np.concatenate([pos, rot], axis=1), ok, mi))
        self._t += 1
        if len(self._pending) > self.config.lookahead_frames:
            return self._emit(t - self.config.lookahead_frames)
        return None

    def finish(self) -> list[OnlineFrame]:
        """The frames still pending (the last `lookahead_frames`), as they stand at the end of the stream."""
        first = self._t - len(self._pending)
        return [self._emit(first + k) for k in range(len(self._pending))]

    def _emit(self, t: int) -> OnlineFrame:
        index, stamp, pose, ok, mi = self._pending.popleft()
        r = t % self._ho_rel.shape[0]
        return OnlineFrame(
            frame_index=index,
            timestamp=stamp,
            pose=pose,
            valid=ok,
            ho_relation=self._ho_rel[r].copy(),
            ho_object=self._ho_obj[r].copy(),
            oo_relation=self._oo_rel[r].copy(),
            oo_object=self._oo_obj[r].copy(),
            ho_mi=mi,
        )

    def graph(self, frame: OnlineFrame) -> SceneGraph:
        """The `SceneGraph` of a frame the stream gave (the same graph `analyze` builds for that frame)."""
        return frame_graph(
            self.entities,
            frame.frame_index,
            frame.timestamp,
            frame.pose.tolist(),
            frame.valid,
            self.hands,
            self.objects,
            frame.ho_relation,
            frame.ho_object,
            frame.oo_relation,
            frame.oo_object,
            frame.ho_mi,
        )
