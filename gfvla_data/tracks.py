"""6D tracks of hands and objects: the engine's input, and the format any perception front-end writes.

On disk (Parquet or CSV), long format, one row per entity per frame:

    frame_index (int)  timestamp (s)  entity (str)  kind (hand|object)  label (str)
    x y z (m, world/table frame)  roll pitch yaw (rad)  [valid (bool), optional]  [confidence (float), optional]

In memory a `Tracks` holds dense arrays over a constant-rate frame grid: position (T, E, 3), orientation (T,
E, 3), valid (T, E). A frame that has no row for an entity, or a row with `valid=false`, is masked (`valid`
False, pose NaN): never invented. Reading validates once; everything downstream trusts a `Tracks`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from gfvla_data.errors import TracksError

Kind = Literal["hand", "object"]
KINDS: tuple[str, ...] = ("hand", "object")
POSE_COLUMNS = ("x", "y", "z", "roll", "pitch", "yaw")
REQUIRED_COLUMNS = ("frame_index", "timestamp", "entity", "kind", "label", *POSE_COLUMNS)
OPTIONAL_COLUMNS = ("valid", "confidence")

# Relative spread of frame intervals tolerated before a stream counts as variable-rate.
FRAME_RATE_TOLERANCE = 0.05
# A table-top entity whose positions span more than this is not in metres (or is a broken track).
MAX_PLAUSIBLE_SPAN_M = 20.0
# Angles beyond this magnitude are not radians (degrees, most likely).
MAX_PLAUSIBLE_ANGLE_RAD = 4 * np.pi


@dataclass(frozen=True)
class Entity:
    """A tracked hand or object."""

    name: str
    kind: Kind
    label: str


@dataclass
class Tracks:
    """Dense 6D tracks on a constant-rate frame grid."""

    entities: tuple[Entity, ...]
    frame_index: np.ndarray  # (T,) int64
    timestamp: np.ndarray  # (T,) float64, seconds
    position: np.ndarray  # (T, E, 3) float64, metres; NaN where masked
    orientation: np.ndarray  # (T, E, 3) float64, roll/pitch/yaw radians; NaN where masked
    valid: np.ndarray  # (T, E) bool
    fps: float
    confidence: np.ndarray | None = None  # (T, E) float64 in [0, 1], when the front-end gives one
    source: str = "<memory>"

    @property
    def num_frames(self) -> int:
        return int(self.timestamp.shape[0])

    @property
    def names(self) -> list[str]:
        return [e.name for e in self.entities]

    def indices(self, kind: Kind) -> list[int]:
        return [i for i, e in enumerate(self.entities) if e.kind == kind]

    @property
    def hands(self) -> list[int]:
        return self.indices("hand")

    @property
    def objects(self) -> list[int]:
        return self.indices("object")

    def entity_index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise TracksError(f"{self.source}: no entity named {name!r}; entities are {self.names}") from None

    def to_frame(self) -> pd.DataFrame:
        """Long-format table (the on-disk layout); masked samples are written with valid=false and NaN pose."""
        t, e = self.valid.shape
        ents = self.entities
        data = {
            "frame_index": np.repeat(self.frame_index, e),
            "timestamp": np.repeat(self.timestamp, e),
            "entity": np.tile([x.name for x in ents], t),
            "kind": np.tile([x.kind for x in ents], t),
            "label": np.tile([x.label for x in ents], t),
        }
        for k, col in enumerate(POSE_COLUMNS[:3]):
            data[col] = self.position[:, :, k].reshape(-1)
        for k, col in enumerate(POSE_COLUMNS[3:]):
            data[col] = self.orientation[:, :, k].reshape(-1)
        data["valid"] = self.valid.reshape(-1)
        if self.confidence is not None:
            data["confidence"] = self.confidence.reshape(-1)
        return pd.DataFrame(data)


def _fail(path: str, msg: str) -> None:
    raise TracksError(f"{path}: {msg}")


def read_tracks(path: str | Path) -> Tracks:
    """Read and validate a tracks file (.parquet or .csv)."""
    path = Path(path)
    src = str(path)
    if not path.exists():
        _fail(src, "no such file; pass a tracks .parquet or .csv (see docs/engine.md, 'Tracks format')")
    try:
        if path.suffix.lower() == ".parquet":
            df = pd.read_parquet(path)
        elif path.suffix.lower() == ".csv":
            df = pd.read_csv(path)
        else:
            _fail(src, f"unknown tracks format {path.suffix!r}; use .parquet or .csv")
    except TracksError:
        raise
    except Exception as exc:  # pandas/pyarrow raise many types for corrupt input
        _fail(
            src,
            f"cannot be read as {path.suffix[1:]} ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''}); "
            "re-export the file",
        )
    return tracks_from_frame(df, source=src)


def write_tracks(tracks: Tracks, path: str | Path) -> None:
    """Write the long-format table (.parquet or .csv), atomically: a temporary file renamed into place."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise TracksError(f"{path}: unknown tracks format {path.suffix!r}; use .parquet or .csv")
    df = tracks.to_frame()
    tmp = path.with_name(path.name + ".partial")
    try:
        if suffix == ".parquet":
            df.to_parquet(tmp, index=False)
        else:
            df.to_csv(tmp, index=False)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def tracks_from_frame(df: pd.DataFrame, source: str = "<frame>") -> Tracks:
    """Validate a long-format table and pivot it into dense `Tracks`."""
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        _fail(source, f"missing column(s) {missing}; a tracks file needs {list(REQUIRED_COLUMNS)}")
    if len(df) == 0:
        _fail(source, "has no rows; a tracks file needs at least one frame")

    kinds = df["kind"].astype(str)
    bad_kind = ~kinds.isin(KINDS)
    if bad_kind.any():
        row = df[bad_kind].iloc[0]
        _fail(
            source,
            f"entity {row['entity']!r} frame {row['frame_index']}: unknown kind {row['kind']!r}; use 'hand' "
            "or 'object'",
        )

    try:
        frame_index = pd.to_numeric(df["frame_index"], errors="raise").to_numpy()
        timestamp = pd.to_numeric(df["timestamp"], errors="raise").to_numpy(dtype=np.float64)
    except (ValueError, TypeError):
        _fail(source, "frame_index and timestamp must be numeric")
    if not np.all(np.isfinite(frame_index)) or np.any(frame_index != np.round(frame_index)):
        _fail(source, "frame_index must hold whole numbers")
    frame_index = frame_index.astype(np.int64)
    if not np.all(np.isfinite(timestamp)):
        i = int(np.flatnonzero(~np.isfinite(timestamp))[0])
        _fail(
            source,
            f"entity {df['entity'].iloc[i]!r} frame {frame_index[i]}: timestamp is NaN/inf; every row needs "
            "a finite time",
        )

    valid = np.ones(len(df), dtype=bool)
    if "valid" in df.columns:
        v = df["valid"]
        if v.dtype != bool:
            v = (
                v.astype(str)
                .str.lower()
                .map({"true": True, "1": True, "false": False, "0": False, "1.0": True, "0.0": False})
            )
            if v.isna().any():
                i = int(np.flatnonzero(v.isna().to_numpy())[0])
                _fail(
                    source,
                    f"entity {df['entity'].iloc[i]!r} frame {frame_index[i]}: valid must be true/false",
                )
        valid = v.to_numpy(dtype=bool)

    entity_names = df["entity"].astype(str).to_numpy()
    # Duplicated (frame, entity) rows.
    key = pd.DataFrame({"f": frame_index, "e": entity_names})
    dup = key.duplicated()
    if dup.any():
        i = int(np.flatnonzero(dup.to_numpy())[0])
        _fail(
            source,
            f"entity {entity_names[i]!r} frame {frame_index[i]}: duplicated row; keep one row per entity per "
            "frame",
        )

    # Entities and their constant kind/label.
    entities: list[Entity] = []
    index_of: dict[str, int] = {}
    labels = df["label"].astype(str).to_numpy()
    kinds_np = kinds.to_numpy()
    for i, name in enumerate(entity_names):
        if name in index_of:
            ent = entities[index_of[name]]
            if ent.kind != kinds_np[i] or ent.label != labels[i]:
                _fail(
                    source,
                    f"entity {name!r} frame {frame_index[i]}: kind/label change from "
                    f"{ent.kind}/{ent.label} to {kinds_np[i]}/{labels[i]}; an entity keeps one kind and label",
                )
            continue
        index_of[name] = len(entities)
        entities.append(Entity(name=name, kind=kinds_np[i], label=labels[i]))

    # Frames: one timestamp per frame_index, strictly increasing.
    frames, first = np.unique(frame_index, return_index=True)
    frame_ts = timestamp[first]
    ts_of_row = frame_ts[np.searchsorted(frames, frame_index)]
    mismatch = np.abs(ts_of_row - timestamp) > 1e-6
    if mismatch.any():
        i = int(np.flatnonzero(mismatch)[0])
        _fail(
            source,
            f"entity {entity_names[i]!r} frame {frame_index[i]}: timestamp {timestamp[i]} differs from "
            f"{ts_of_row[i]} of other rows of that frame; rows of a frame share one timestamp",
        )
    dts = np.diff(frame_ts)
    if np.any(dts <= 0):
        k = int(np.flatnonzero(dts <= 0)[0])
        _fail(
            source,
            f"frame {frames[k + 1]}: timestamp {frame_ts[k + 1]} is not after frame {frames[k]} "
            f"({frame_ts[k]}); timestamps must increase with frame_index",
        )

    # Constant frame rate on the frame_index grid: dt per index step must be constant.
    if len(frames) >= 2:
        steps = np.diff(frames)
        per_step = dts / steps
        period = float(np.median(per_step))
        bad = np.abs(per_step - period) > FRAME_RATE_TOLERANCE * period
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            _fail(
                source,
                f"frame {frames[k + 1]}: interval {per_step[k]:.4f} s per frame differs from the median "
                f"{period:.4f} s (variable frame rate or a gap in timestamps); resample first with "
                "'gfvla tracks resample --fps N'",
            )
        fps = 1.0 / period
    else:
        fps = 30.0

    # Dense grid over frame_index, missing frames masked.
    f0 = int(frames[0])
    grid = np.arange(f0, int(frames[-1]) + 1, dtype=np.int64)
    t_count, e_count = len(grid), len(entities)
    grid_ts = frame_ts[0] + (grid - f0) / fps
    grid_ts[frames - f0] = frame_ts  # keep recorded times exactly where frames exist
    pose = df[list(POSE_COLUMNS)].apply(pd.to_numeric, errors="coerce").to_numpy(dtype=np.float64)
    fi = frame_index - f0
    ei = np.array([index_of[n] for n in entity_names], dtype=np.int64)

    bad_pose = valid & ~np.all(np.isfinite(pose), axis=1)
    if bad_pose.any():
        i = int(np.flatnonzero(bad_pose)[0])
        col = POSE_COLUMNS[int(np.flatnonzero(~np.isfinite(pose[i]))[0])]
        _fail(
            source,
            f"entity {entity_names[i]!r} frame {frame_index[i]}: {col} is NaN/inf in a valid row; "
            "mark undetected frames with valid=false instead",
        )

    position = np.full((t_count, e_count, 3), np.nan)
    orientation = np.full((t_count, e_count, 3), np.nan)
    mask = np.zeros((t_count, e_count), dtype=bool)
    position[fi[valid], ei[valid]] = pose[valid, :3]
    orientation[fi[valid], ei[valid]] = pose[valid, 3:]
    mask[fi[valid], ei[valid]] = True

    confidence = None
    if "confidence" in df.columns:
        confidence = np.zeros((t_count, e_count))
        conf = pd.to_numeric(df["confidence"], errors="coerce").to_numpy(dtype=np.float64)
        confidence[fi, ei] = np.where(np.isfinite(conf), conf, 0.0)

    tracks = Tracks(
        entities=tuple(entities),
        frame_index=grid,
        timestamp=grid_ts,
        position=position,
        orientation=orientation,
        valid=mask,
        fps=float(fps),
        confidence=confidence,
        source=source,
    )
    check_plausible(tracks)
    return tracks


def check_plausible(tracks: Tracks) -> None:
    """Refuse tracks whose units are implausible for a table-top scene (mm as m, degrees as rad)."""
    for j, ent in enumerate(tracks.entities):
        ok = tracks.valid[:, j]
        if not ok.any():
            continue
        p = tracks.position[ok, j]
        span = p.max(axis=0) - p.min(axis=0)
        mag = np.abs(p).max(axis=0)
        if span.max() > MAX_PLAUSIBLE_SPAN_M or mag.max() > 10 * MAX_PLAUSIBLE_SPAN_M:
            k = int(np.argmax(np.abs(p).max(axis=1)))
            frame = int(tracks.frame_index[np.flatnonzero(ok)[k]])
            _fail(
                tracks.source,
                f"entity {ent.name!r} frame {frame}: positions span {span.max():.1f} m; "
                "x/y/z must be metres (millimetres? divide by 1000)",
            )
        a = np.abs(tracks.orientation[ok, j])
        if a.max() > MAX_PLAUSIBLE_ANGLE_RAD:
            k = int(np.argmax(a.max(axis=1)))
            frame = int(tracks.frame_index[np.flatnonzero(ok)[k]])
            _fail(
                tracks.source,
                f"entity {ent.name!r} frame {frame}: angle {a.max():.1f} rad is implausible; "
                "roll/pitch/yaw must be radians (degrees? multiply by pi/180)",
            )


def resample_tracks(tracks: Tracks, fps: float, max_gap_s: float = 0.25) -> Tracks:
    """Resample onto a constant `fps` grid spanning the recording.

    Positions are interpolated linearly and orientations by slerp between the two neighbouring valid samples
    of each entity. A grid time is masked when its neighbouring valid samples are more than `max_gap_s` apart
    (a detection gap is never bridged by invention) or when it lies outside the entity's valid span.
    """
    from scipy.spatial.transform import Rotation, Slerp

    if fps <= 0:
        raise TracksError(f"{tracks.source}: resample fps must be positive, got {fps}")
    t0, t1 = float(tracks.timestamp[0]), float(tracks.timestamp[-1])
    n = int(np.floor((t1 - t0) * fps + 1e-9)) + 1
    grid = t0 + np.arange(n) / fps
    e_count = len(tracks.entities)
    position = np.full((n, e_count, 3), np.nan)
    orientation = np.full((n, e_count, 3), np.nan)
    valid = np.zeros((n, e_count), dtype=bool)
    for j in range(e_count):
        ok = tracks.valid[:, j]
        ts = tracks.timestamp[ok]
        if len(ts) < 2:
            continue
        hi = np.searchsorted(ts, grid, side="left")
        hi = np.clip(hi, 1, len(ts) - 1)
        lo = hi - 1
        # A grid time on a valid sample is that sample, whatever gap follows or precedes it.
        on_sample = (np.abs(ts[hi] - grid) <= 1e-9) | (np.abs(ts[lo] - grid) <= 1e-9)
        inside = (
            (grid >= ts[0] - 1e-9)
            & (grid <= ts[-1] + 1e-9)
            & ((ts[hi] - ts[lo] <= max_gap_s + 1e-9) | on_sample)
        )
        pos = tracks.position[ok, j]
        for k in range(3):
            position[inside, j, k] = np.interp(grid[inside], ts, pos[:, k])
        rot = Rotation.from_euler("xyz", tracks.orientation[ok, j])
        slerp = Slerp(ts, rot)
        orientation[inside, j] = slerp(np.clip(grid[inside], ts[0], ts[-1])).as_euler("xyz")
        valid[inside, j] = True
    return Tracks(
        entities=tracks.entities,
        frame_index=np.arange(n, dtype=np.int64),
        timestamp=grid,
        position=position,
        orientation=orientation,
        valid=valid,
        fps=float(fps),
        confidence=None,
        source=tracks.source,
    )


def make_tracks(
    entities: list[Entity] | tuple[Entity, ...],
    position: np.ndarray,
    fps: float,
    orientation: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    t0: float = 0.0,
    source: str = "<memory>",
) -> Tracks:
    """Build `Tracks` from arrays (for generators and tests); masked samples get NaN pose."""
    position = np.asarray(position, dtype=np.float64).copy()
    t_count, e_count, _ = position.shape
    orientation = (
        np.zeros_like(position) if orientation is None else np.asarray(orientation, dtype=np.float64).copy()
    )
    valid = np.ones((t_count, e_count), dtype=bool) if valid is None else np.asarray(valid, dtype=bool).copy()
    position[~valid] = np.nan
    orientation[~valid] = np.nan
    return Tracks(
        entities=tuple(entities),
        frame_index=np.arange(t_count, dtype=np.int64),
        timestamp=t0 + np.arange(t_count) / fps,
        position=position,
        orientation=orientation,
        valid=valid,
        fps=float(fps),
        source=source,
    )
