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

import dataclasses
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from gfvla_data.config import EngineConfig
from gfvla_data.errors import GfvlaError
from gfvla_data.features import AXES_3D, AXES_PLANAR, smoothed_positions
from gfvla_data.graphs import frame_graph
from gfvla_data.interactions import FrameLabels
from gfvla_data.online_rules import OnlineState, label_frames, online_step, parameters, write_frame
from gfvla_data.scene_graph import SceneGraph
from gfvla_data.streaming import StreamSignals, signals_step
from gfvla_data.tracks import Entity, Tracks


def online_config(base: EngineConfig | None = None, lookahead_frames: int = 0) -> EngineConfig:
    """`base` (default: the defaults) as the online engine runs it: trailing windows, the offline-only rules
    off (what `recipes/engine_online.yaml` gives)."""
    return dataclasses.replace(
        base or EngineConfig(),
        window_mode="causal",
        online=True,
        lookahead_frames=lookahead_frames,
        refine_boundaries=False,
        confirm_eoo_by_release=False,
        eoo_partner_stays=False,
    )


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
class FrameLayout:
    """Where each part of a frame lies in `OnlineFrame.data`: pose, validity, the four label rows, the MI."""

    entities: int
    hands: int
    objects: int

    @property
    def offsets(self) -> tuple[int, int, int, int]:
        """Start of the validity, the labels (4 rows of `hands`), the MI (hands x objects), and the length."""
        e, h, o = self.entities, self.hands, self.objects
        return 6 * e, 7 * e, 7 * e + 4 * h, 7 * e + 4 * h + h * o


@dataclass(frozen=True)
class OnlineFrame:
    """One frame's final relations, as the stream gives it (one packed row: a frame costs one copy).
    Object slots index `OnlineEngine.objects`."""

    frame_index: int
    timestamp: float
    data: np.ndarray  # (layout length,) float64
    layout: FrameLayout

    @property
    def pose(self) -> np.ndarray:
        """(E, 6) x y z roll pitch yaw."""
        return self.data[: 6 * self.layout.entities].reshape(self.layout.entities, 6)

    @property
    def valid(self) -> np.ndarray:
        """(E,) bool."""
        ok, labels, _, _ = self.layout.offsets
        return self.data[ok:labels] > 0.5

    def _labels(self, row: int) -> np.ndarray:
        start = self.layout.offsets[1] + row * self.layout.hands
        return self.data[start : start + self.layout.hands].astype(np.int64)

    @property
    def ho_relation(self) -> np.ndarray:
        """(H,) NONE | COUPLED_MOTION | DOCKED."""
        return self._labels(0)

    @property
    def ho_object(self) -> np.ndarray:
        """(H,) object slot, -1 = none."""
        return self._labels(1)

    @property
    def oo_relation(self) -> np.ndarray:
        """(H,) NONE | E_OO | T_OO."""
        return self._labels(2)

    @property
    def oo_object(self) -> np.ndarray:
        """(H,) slot of the background object, -1 = none."""
        return self._labels(3)

    @property
    def ho_mi(self) -> np.ndarray:
        """(H, O) windowed hand-object MI, nats."""
        _, _, start, end = self.layout.offsets
        return self.data[start:end].reshape(self.layout.hands, self.layout.objects)


def _pack(arrays: list[np.ndarray], dtype) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """One buffer holding every array (copied in), the layout (offset, then up to 3 dims, per array) and the
    arrays again as views into the buffer: the stream's state crosses into compiled code as two arguments."""
    layout = np.zeros((len(arrays), 4), dtype=np.int64)
    offset = 0
    for k, a in enumerate(arrays):
        layout[k, 0] = offset
        layout[k, 1 : 1 + a.ndim] = a.shape
        offset += a.size
    buffer = np.empty(max(offset, 1), dtype=dtype)
    views = []
    for k, a in enumerate(arrays):
        v = buffer[layout[k, 0] : layout[k, 0] + a.size].reshape(a.shape)
        v[...] = a
        views.append(v)
    return buffer, layout, views


@njit(cache=True, inline="always")
def _v1(b, lay, k):
    o = lay[k, 0]
    return b[o : o + lay[k, 1]]


@njit(cache=True, inline="always")
def _v2(b, lay, k):
    o, n1, n2 = lay[k, 0], lay[k, 1], lay[k, 2]
    return b[o : o + n1 * n2].reshape((n1, n2))


@njit(cache=True, inline="always")
def _v3(b, lay, k):
    o, n1, n2, n3 = lay[k, 0], lay[k, 1], lay[k, 2], lay[k, 3]
    return b[o : o + n1 * n2 * n3].reshape((n1, n2, n3))


# The order of the arrays in the two buffers (`OnlineEngine.__init__` packs them; `_push` unpacks them).
FLOATS = (
    "clnc sm_ring sm_state sm sym snapped acc mi_axes mi last_raw ring anchor_sum noise oo_ref fp rows raw sf "
    "hand_sum"
).split()
INTS = (
    "xi yi have mi_ring tables counts size anchor_n moving changed_at prev released hands objs ip out si hand_n"
).split()


@njit(cache=True)
def _push(t, pos, rot, valid, fb, fl, ib, il):  # pragma: no cover - compiled
    """One frame through the stream: signals, the rules' step, the pending frames' packed rows (`FrameLayout`).
    The state is two buffers with their layouts (see `FLOATS`, `INTS`)."""
    clnc, sm_ring, sm_state, sm, sym = (
        _v1(fb, fl, 0),
        _v2(fb, fl, 1),
        _v2(fb, fl, 2),
        _v1(fb, fl, 3),
        _v1(fb, fl, 4),
    )
    snapped, acc, mi_axes, mi = _v1(fb, fl, 5), _v2(fb, fl, 6), _v1(fb, fl, 7), _v1(fb, fl, 8)
    last_raw, ring, anchor_sum, noise = _v2(fb, fl, 9), _v3(fb, fl, 10), _v2(fb, fl, 11), _v2(fb, fl, 12)
    oo_ref, fp, rows, raw, sf = (
        _v1(fb, fl, 13),
        _v1(fb, fl, 14),
        _v2(fb, fl, 15),
        _v1(fb, fl, 16),
        _v1(fb, fl, 17),
    )
    hand_sum, hand_n = _v2(fb, fl, 18), _v1(ib, il, 17)
    xi, yi, have, mi_ring, tables = (
        _v1(ib, il, 0),
        _v1(ib, il, 1),
        _v1(ib, il, 2),
        _v3(ib, il, 3),
        _v3(ib, il, 4),
    )
    counts, size, anchor_n, moving = _v2(ib, il, 5), _v1(ib, il, 6), _v1(ib, il, 7), _v1(ib, il, 8)
    changed_at, prev, released, hands = _v1(ib, il, 9), _v2(ib, il, 10), _v1(ib, il, 11), _v1(ib, il, 12)
    objs, ip, out, si = _v1(ib, il, 13), _v1(ib, il, 14), _v2(ib, il, 15), _v1(ib, il, 16)
    n_smooth, window, mm, a_count, labels = si[0], si[1], si[2] == 1, si[3], si[4]
    quantum, margin = sf[0], sf[1]
    e_count, h_count = pos.shape[0], hands.shape[0]
    slot = t % rows.shape[0]
    row = rows[slot]
    for e in range(e_count):
        ok = valid[e]
        for x in range(3):
            ok = ok and np.isfinite(pos[e, x])
        row[6 * e_count + e] = 1.0 if ok else 0.0
        for x in range(3):
            row[6 * e + x] = pos[e, x]
            row[6 * e + 3 + x] = rot[e, x]
        for x in range(a_count):
            raw[e * a_count + x] = pos[e, x] if ok else np.nan
    signals_step(
        raw, t, n_smooth, window, quantum, margin, mm, xi, yi, clnc, sm_ring, sm_state, sm, have, sym, snapped,
        mi_ring, tables, counts, size, acc, mi_axes, mi,
    )  # fmt: skip
    online_step(
        t, raw.reshape(e_count, a_count), sm.reshape(e_count, a_count), hands, objs, fp, ip, last_raw, ring,
        anchor_sum, anchor_n, noise, moving, changed_at, prev, released, oo_ref, hand_sum, hand_n, out,
    )  # fmt: skip
    ho_rel = rows[:, labels : labels + h_count]
    ho_obj = rows[:, labels + h_count : labels + 2 * h_count]
    oo_rel = rows[:, labels + 2 * h_count : labels + 3 * h_count]
    oo_obj = rows[:, labels + 3 * h_count : labels + 4 * h_count]
    write_frame(t, out, ho_rel, ho_obj, oo_rel, oo_obj)
    start = rows.shape[1] - mi.shape[0]
    for p in range(mi.shape[0]):
        row[start + p] = mi[p]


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
        self._axes = len(AXES_PLANAR if config.planar else AXES_3D)
        e_count, h_count, o_count = len(self.entities), len(self.hands), len(self.objects)
        sig = StreamSignals(self.hands, self.objects, e_count, self._axes, fps, config)
        fp, ip = parameters(config, fps)
        rules = OnlineState.new(e_count, self._axes, h_count, o_count)
        n = config.lookahead_frames + 1  # the frames not yet final, as a ring of packed rows
        self.layout = FrameLayout(e_count, h_count, o_count)
        _, labels, _, length = self.layout.offsets
        rows = np.zeros((n, length))
        rows[:, labels + h_count : labels + 2 * h_count] = -1  # no object
        rows[:, labels + 3 * h_count : labels + 4 * h_count] = -1
        arrays = dict(vars(sig), **vars(rules))
        arrays.update(
            fp=fp,
            ip=ip,
            rows=rows,
            raw=np.empty(e_count * self._axes),
            hands=np.array(self.hands, dtype=np.int64),
            objs=np.array(self.objects, dtype=np.int64),
            out=np.zeros((h_count, 5), dtype=np.int64),
            sf=np.array([sig.quantum, sig.margin]),
            si=np.array([sig.n_smooth, sig.window, int(sig.mm), self._axes, labels], dtype=np.int64),
        )
        self._fb, self._fl, floats = _pack([arrays[k] for k in FLOATS], np.float64)
        self._ib, self._il, _ = _pack([arrays[k] for k in INTS], np.int64)
        self._rows = floats[FLOATS.index("rows")]
        self._stamps: deque[tuple[int, float]] = deque()
        self._all_valid = np.ones(e_count, dtype=np.bool_)
        self._no_rotation = np.zeros((e_count, 3))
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
        pos = np.asarray(position, dtype=np.float64)
        if pos.shape != self._no_rotation.shape:
            raise GfvlaError(
                f"push: position has shape {pos.shape}; expected {self._no_rotation.shape}, one row per entity"
            )
        rot = self._no_rotation if orientation is None else np.asarray(orientation, dtype=np.float64)
        ok = self._all_valid if valid is None else np.asarray(valid, dtype=np.bool_)
        if rot.shape != pos.shape or ok.shape != pos.shape[:1]:
            raise GfvlaError(
                f"push: orientation {rot.shape} and valid {ok.shape} must be ({pos.shape[0]}, 3) and "
                f"({pos.shape[0]},), one row per entity like the position"
            )
        t = self._t
        _push(t, pos, rot, ok, self._fb, self._fl, self._ib, self._il)
        index = t if frame_index is None else int(frame_index)
        self._stamps.append((index, t / self.fps if timestamp is None else float(timestamp)))
        self._t += 1
        if len(self._stamps) > self.config.lookahead_frames:
            return self._emit(t - self.config.lookahead_frames)
        return None

    def finish(self) -> list[OnlineFrame]:
        """The frames still pending (the last `lookahead_frames`), as they stand at the end of the stream."""
        first = self._t - len(self._stamps)
        return [self._emit(first + k) for k in range(len(self._stamps))]

    def _emit(self, t: int) -> OnlineFrame:
        index, stamp = self._stamps.popleft()
        return OnlineFrame(index, stamp, self._rows[t % self._rows.shape[0]].copy(), self.layout)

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
