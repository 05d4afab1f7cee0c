"""Per-frame information features of a scene: what the interaction state machine and the scene graphs read.

`compute_features(tracks, config)` turns dense `Tracks` into `InfoFeatures`, every array indexed by frame
first. All signals of one kind go through one kernel call (columns stacked), see `gfvla_data.infotheory`.

Rules (the paper's, with its open choices fixed by `EngineConfig`):

* Positions use the axes x, y, z, or x, y when `config.planar`. With `config.smoothing_samples > 1` each axis is
  first replaced by its centred moving average over that many samples (trailing with `config.online`; masked
  samples are left out of the average and stay masked).
* Entropy of an entity: per-axis windowed entropy of its quantized position (`config.quantum_m`); `entropy_total`
  sums the axes.
* Hand-object MI: per-axis windowed MI between the hand's and the object's quantized coordinate, summed over the
  axes. A sample counts only where both entities are valid.
* Rigid coupling (`config.rigid_coupling`): per-axis windowed entropy of the quantized hand-object offset
  (hand minus object, dead-band quantized with a margin of at least half a quantum), summed over the axes.
* Distances: Euclidean over the used axes, instantaneous, then window-averaged (valid samples only).
* Object-object distance entropy: windowed entropy of the quantized instantaneous distance.
* Trends: `is_decreasing` over `config.trend_samples` samples with `config.trend_rule` (NaN samples skipped).
* Object-object matrices are symmetric; their diagonal is 0 (an object's distance to itself, and that constant's
  entropy). Windows without a valid sample give NaN (trends: False).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from gfvla_data.config import EngineConfig
from gfvla_data.denoise import snap_rows
from gfvla_data.infotheory import (
    decreasing_of_rows,
    entropy_of_rows,
    mean_of_rows,
    mutual_information_of_rows,
)
from gfvla_data.tracks import Tracks

AXES_3D = ("x", "y", "z")
AXES_PLANAR = ("x", "y")


@dataclass
class InfoFeatures:
    fps: float
    window: int  # samples
    axes: tuple[str, ...]  # ("x","y","z") or ("x","y") in planar mode
    hands: list[int]  # entity indices into tracks.entities
    objects: list[int]
    entropy: np.ndarray  # (T, E, A) per-axis entropy of each entity's quantized position
    entropy_total: np.ndarray  # (T, E) sum over axes
    ho_mi: np.ndarray  # (T, H, O) hand-object MI summed over axes (paper's rule)
    ho_distance: np.ndarray  # (T, H, O) window mean of the instantaneous Euclidean distance (planar: xy)
    ho_mi_decreasing: np.ndarray  # (T, H, O) bool, is_decreasing(ho_mi) with config.trend_samples/trend_rule
    oo_distance: np.ndarray  # (T, O, O) window mean distance, symmetric, diagonal 0
    oo_distance_entropy: (
        np.ndarray
    )  # (T, O, O) windowed entropy of the quantized instantaneous distance, symmetric
    oo_entropy_decreasing: np.ndarray  # (T, O, O) bool, is_decreasing(oo_distance_entropy)
    ho_offset_entropy: np.ndarray | None = (
        None  # (T, H, O) entropy of the quantized hand-object offset, summed
    )
    # over axes (the rigid-coupling check); None = not computed

    @property
    def num_frames(self) -> int:
        return int(self.entropy.shape[0])


def _position_rows(tracks: Tracks, config: EngineConfig) -> tuple[np.ndarray, tuple[str, ...]]:
    """(E, A, T) positions on the used axes (smoothed if asked), NaN where masked: one row per coordinate, the
    layout the windowed kernels read."""
    axes = AXES_PLANAR if config.planar else AXES_3D
    pos = np.array(tracks.position[:, :, : len(axes)], dtype=np.float64)
    valid = tracks.valid & np.all(np.isfinite(pos), axis=2)
    pos[~valid] = np.nan
    t_count, e_count, a_count = pos.shape
    rows = np.ascontiguousarray(pos.transpose(1, 2, 0))
    if config.smoothing_samples > 1 and pos.size:
        # Online the average trails (it may not read a sample after the frame); offline it is centred.
        mode = "causal" if config.online else "centered"
        rows = mean_of_rows(rows.reshape(e_count * a_count, t_count), config.smoothing_samples, mode)
        rows = rows.reshape(e_count, a_count, t_count)
        rows[np.broadcast_to(~valid.T[:, None, :], rows.shape)] = np.nan  # the average bridges nothing
    return rows, axes


def smoothed_positions(tracks: Tracks, config: EngineConfig) -> np.ndarray:
    """(T, E, A) positions on the used axes, smoothed as the features see them, NaN where masked."""
    return np.ascontiguousarray(_position_rows(tracks, config)[0].transpose(2, 0, 1))


@njit(cache=True)
def _pair_distance_rows(rows, a, b):  # pragma: no cover - compiled
    """(len(a), T) instantaneous distance between entities a[k] and b[k] of (E, A, T) position rows; NaN where
    either is masked."""
    a_count, t_count = rows.shape[1], rows.shape[2]
    out = np.empty((len(a), t_count))
    for k in range(len(a)):
        for t in range(t_count):
            s = 0.0
            for x in range(a_count):
                d = rows[a[k], x, t] - rows[b[k], x, t]
                s += d * d
            out[k, t] = np.sqrt(s)
    return out


@njit(cache=True)
def _mirror_pairs(upper, iu, ju, full):  # pragma: no cover - compiled
    """full[t, iu[k], ju[k]] = full[t, ju[k], iu[k]] = upper[k, t]: (pairs, T) upper-triangle rows into a
    (T, O, O) matrix per frame."""
    for t in range(upper.shape[1]):
        for k in range(len(iu)):
            full[t, iu[k], ju[k]] = upper[k, t]
            full[t, ju[k], iu[k]] = upper[k, t]


def _sum_axes(rows: np.ndarray) -> np.ndarray:
    """(N, A, T) -> (N, T): the sum over the axes, added in axis order from 0 (NaN if any term is NaN)."""
    total = np.zeros((rows.shape[0], rows.shape[2]))
    for k in range(rows.shape[1]):
        total += rows[:, k, :]
    return total


def _frames_first(rows: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """(N, T) rows -> a C-contiguous (T, *shape) array (shape's product is N)."""
    return np.ascontiguousarray(rows.T).reshape(rows.shape[1], *shape)


def _sum_last(values: np.ndarray) -> np.ndarray:
    """Sum over the (short) last axis, NaN if any term is NaN."""
    total = np.zeros(values.shape[:-1])
    for k in range(values.shape[-1]):
        total += values[..., k]
    return total


def compute_features(tracks: Tracks, config: EngineConfig) -> InfoFeatures:
    """All entropies, hand-object MIs, distances and trends of a recording (see the module docstring)."""
    config.validate()
    window = config.window_samples(tracks.fps)
    mode, est, quantum = config.window_mode, config.estimator, config.quantum_m
    # Every signal is kept as a row over frames, the layout the kernels read; outputs are frame-first.
    rows, axes = _position_rows(tracks, config)  # (E, A, T)
    e_count, a_count, t_count = rows.shape
    hands, objects = list(tracks.hands), list(tracks.objects)
    h_count, o_count = len(hands), len(objects)

    # Symbols come from dead-band quantized coordinates (config.deadband_m; 0 = plain floor), distances from `rows`.
    flat = rows.reshape(e_count * a_count, t_count)
    sym = snap_rows(flat, quantum, config.deadband_m).reshape(rows.shape) if config.deadband_m > 0 else rows

    # Entity entropies: E*A rows, one call.
    ent = entropy_of_rows(sym.reshape(e_count * a_count, t_count), window, quantum, mode=mode, estimator=est)
    entropy = _frames_first(ent, (e_count, a_count))
    entropy_total = _sum_last(entropy)

    # Hand-object pairs, hand-major: pair k = (hands[k // O], objects[k % O]).
    ph = np.array([h for h in hands for _ in objects], dtype=np.int64)
    po = np.array([o for _ in hands for o in objects], dtype=np.int64)
    n_ho = len(ph)
    mi = mutual_information_of_rows(
        sym[ph].reshape(n_ho * a_count, t_count),
        sym[po].reshape(n_ho * a_count, t_count),
        window,
        quantum,
        mode=mode,
        estimator=est,
    )
    ho_mi = _sum_axes(mi.reshape(n_ho, a_count, t_count))  # (pairs, T)
    ho_distance = mean_of_rows(_pair_distance_rows(rows, ph, po), window, mode)
    ho_mi_dec = decreasing_of_rows(ho_mi, config.trend_samples, config.trend_rule)
    # Rigid coupling: a block carried by the hand keeps its offset to the hand, so the offset's entropy stays
    # near 0 while the block's own entropy is high.
    ho_off_ent = None
    if config.rigid_coupling:
        offset = (rows[ph] - rows[po]).reshape(n_ho * a_count, t_count)
        # Half a quantum of dead band: a held block's offset (the difference of two noisy tracks, so sqrt(2)
        # times their noise) starts on any bin edge and must not flicker across it; real slip moves it by whole bins.
        off_sym = snap_rows(offset, quantum, max(config.deadband_m, quantum / 2))
        off = entropy_of_rows(off_sym, window, quantum, mode=mode, estimator=est)
        ho_off_ent = _frames_first(_sum_axes(off.reshape(n_ho, a_count, t_count)), (h_count, o_count))

    # Object-object pairs a < b (upper triangle), then mirrored.
    iu, ju = np.triu_indices(o_count, k=1)
    iu, ju = iu.astype(np.int64), ju.astype(np.int64)
    obj = np.array(objects, dtype=np.int64)
    oo_inst = _pair_distance_rows(rows, obj[iu], obj[ju])  # (pairs, T)
    oo_mean = mean_of_rows(oo_inst, window, mode)
    oo_sym = snap_rows(oo_inst, quantum, config.deadband_m) if config.deadband_m > 0 else oo_inst
    oo_ent = entropy_of_rows(oo_sym, window, quantum, mode=mode, estimator=est)
    oo_dec = decreasing_of_rows(oo_ent, config.trend_samples, config.trend_rule)

    def square(upper: np.ndarray, dtype) -> np.ndarray:
        full = np.zeros((t_count, o_count, o_count), dtype=dtype)
        _mirror_pairs(upper, iu, ju, full)
        return full

    return InfoFeatures(
        fps=float(tracks.fps),
        window=window,
        axes=axes,
        hands=hands,
        objects=objects,
        entropy=entropy,
        entropy_total=entropy_total,
        ho_mi=_frames_first(ho_mi, (h_count, o_count)),
        ho_distance=_frames_first(ho_distance, (h_count, o_count)),
        ho_mi_decreasing=_frames_first(ho_mi_dec, (h_count, o_count)),
        oo_distance=square(oo_mean, np.float64),
        oo_distance_entropy=square(oo_ent, np.float64),
        oo_entropy_decreasing=square(oo_dec, np.bool_),
        ho_offset_entropy=ho_off_ent,
    )


def as_columns(features: InfoFeatures, tracks: Tracks) -> dict[str, np.ndarray]:
    """Flat per-frame float32 columns (T,) with stable names, for datasets and plots.

    Names use entity names from `tracks` (booleans become 0.0/1.0, NaN stays NaN):

    * ``entropy/<entity>/<axis>`` and ``entropy_total/<entity>`` for every entity;
    * ``mi/<hand>/<object>``, ``distance/<hand>/<object>``, ``mi_decreasing/<hand>/<object>``;
    * ``oo_distance/<a>/<b>``, ``oo_distance_entropy/<a>/<b>``, ``oo_entropy_decreasing/<a>/<b>`` for each object
      pair with a before b in `features.objects` order.

    Order: entities in track order, hands then objects in index order, axes in `features.axes` order.
    """
    names = tracks.names
    cols: dict[str, np.ndarray] = {}

    def put(name: str, values: np.ndarray) -> None:
        cols[name] = np.ascontiguousarray(values, dtype=np.float32)

    for e, name in enumerate(names):
        for a, axis in enumerate(features.axes):
            put(f"entropy/{name}/{axis}", features.entropy[:, e, a])
    for e, name in enumerate(names):
        put(f"entropy_total/{name}", features.entropy_total[:, e])
    for i, h in enumerate(features.hands):
        for j, o in enumerate(features.objects):
            put(f"mi/{names[h]}/{names[o]}", features.ho_mi[:, i, j])
            put(f"distance/{names[h]}/{names[o]}", features.ho_distance[:, i, j])
            put(f"mi_decreasing/{names[h]}/{names[o]}", features.ho_mi_decreasing[:, i, j])
    objs = features.objects
    for i in range(len(objs)):
        for j in range(i + 1, len(objs)):
            a, b = names[objs[i]], names[objs[j]]
            put(f"oo_distance/{a}/{b}", features.oo_distance[:, i, j])
            put(f"oo_distance_entropy/{a}/{b}", features.oo_distance_entropy[:, i, j])
            put(f"oo_entropy_decreasing/{a}/{b}", features.oo_entropy_decreasing[:, i, j])
    return cols
