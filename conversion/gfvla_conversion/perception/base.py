"""What every perception back-end takes and gives.

A back-end turns the cameras of one demonstration into `Detections`: `Tracks` on the video's frame grid (one
row per frame, frame i = video frame i), a per-frame confidence, and, for hands, an openness when it can see
one. Frames where an entity was not seen are masked (`valid` False, pose NaN), never filled in.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from gfvla_conversion.common.episode import CameraCalibration, FrameSource
from gfvla_conversion.perception.markers import MarkerMap
from gfvla_data.tracks import Entity, Tracks, make_tracks


@dataclass
class PerceptionInput:
    """One demonstration as a back-end sees it (all streams lazy, all on one grid of `num_frames`).

    A stream's frames may be read-only (`read_demo` hands the same frames to the dataset writer afterwards): a
    back-end that changes a frame, or gives it to a library that wants a writable array, copies it first."""

    source: Path
    fps: float
    num_frames: int
    cameras: dict[str, FrameSource]
    depth: dict[str, FrameSource] = field(default_factory=dict)
    calibration: dict[str, CameraCalibration] = field(default_factory=dict)
    markers: MarkerMap | None = None


@dataclass
class Detections:
    tracks: Tracks  # world frame, on the video grid; tracks.confidence (T, E) is 0 where not detected
    openness: dict[str, np.ndarray] = field(
        default_factory=dict
    )  # hand entity -> (T,) in [0, 1], NaN = unknown
    notes: dict = field(default_factory=dict)  # the back-end's assumptions, stored in the episode's metadata


class Backend(Protocol):
    name: str

    def detect(self, inp: PerceptionInput) -> Detections: ...

    def entities(self, source: Path) -> list[Entity] | None:
        """The entities `detect` will report for the demo folder `source`, known without running perception
        (the pre-scan fixes the dataset's roster from them); None when only detection can tell."""
        ...


def detections_from_arrays(
    entities: list[Entity],
    fps: float,
    position: np.ndarray,
    orientation: np.ndarray,
    confidence: np.ndarray,
    source: str,
    openness: dict[str, np.ndarray] | None = None,
    notes: dict | None = None,
) -> Detections:
    """Pack per-frame arrays (NaN where not detected) into `Detections`."""
    valid = np.all(np.isfinite(position), axis=2) & np.all(np.isfinite(orientation), axis=2)
    tracks = make_tracks(
        entities,
        np.nan_to_num(position),
        fps,
        orientation=np.nan_to_num(orientation),
        valid=valid,
        source=source,
    )
    tracks.confidence = np.where(valid, np.nan_to_num(confidence), 0.0)
    return Detections(tracks=tracks, openness=openness or {}, notes=notes or {})


def merge_detections(parts: list[Detections], source: str) -> Detections:
    """Union of several back-ends' entities, in order; an entity seen by two back-ends keeps the first one's."""
    entities: list[Entity] = []
    cols: list[tuple[Detections, int]] = []
    for det in parts:
        for j, ent in enumerate(det.tracks.entities):
            if ent.name not in {e.name for e in entities}:
                entities.append(ent)
                cols.append((det, j))
    fps = parts[0].tracks.fps
    pos = np.stack([d.tracks.position[:, j] for d, j in cols], axis=1)
    ori = np.stack([d.tracks.orientation[:, j] for d, j in cols], axis=1)
    conf = np.stack(
        [
            d.tracks.confidence[:, j]
            if d.tracks.confidence is not None
            else d.tracks.valid[:, j].astype(float)
            for d, j in cols
        ],
        axis=1,
    )
    openness: dict[str, np.ndarray] = {}
    notes: dict = {}
    for det in parts:
        for k, v in det.openness.items():
            openness.setdefault(k, v)
        notes.update(det.notes)
    return detections_from_arrays(entities, fps, pos, ori, conf, source, openness, notes)
