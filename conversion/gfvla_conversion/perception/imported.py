"""`tracks` back-end: import the output of any other tracker, written in the engine's tracks format.

The file (.parquet or .csv, `gfvla_data.tracks`) is validated by `read_tracks`, then put on the video's frames:

- `align="frame_index"` (default): row frame f is video frame f - `frame_offset`; the tracks' fps must match the
  video's (within 1 %).
- `align="timestamp"`: video frame k is at k / fps; a row at time t lands on k = round((t - time_offset_s) * fps).
  Tracks at another rate are first resampled to the video's fps (`resample_tracks`: linear/slerp, gaps longer
  than 0.25 s stay masked).

Video frames without a row stay masked. Rows that fall outside the video are refused (a wrong file or offset),
except for at most `slack_frames` at either end. The default path is `<demo>/tracks.parquet` (or `.csv`); it
is never `ground_truth/`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gfvla_conversion.perception.base import Detections, PerceptionInput, detections_from_arrays
from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import Entity, read_tracks, resample_tracks


@dataclass
class ImportedTracksBackend:
    name: str = "tracks"
    path: str | None = None
    align: str = "frame_index"
    frame_offset: int = 0
    time_offset_s: float = 0.0
    slack_frames: int = 1

    def tracks_file(self, folder: Path) -> Path:
        """The tracks file of the demo folder `folder` (the `path` option, else tracks.parquet or tracks.csv)."""
        if self.path:
            return Path(self.path)
        for p in (folder / "tracks.parquet", folder / "tracks.csv"):
            if p.exists():
                return p
        raise GfvlaError(
            f"{folder}: no tracks.parquet/.csv for the tracks back-end; put your tracker's output "
            "there or pass the option path"
        )

    def entities(self, source: Path) -> list[Entity]:
        return list(read_tracks(self.tracks_file(source)).entities)  # the file's header

    def detect(self, inp: PerceptionInput) -> Detections:
        path = self.tracks_file(inp.source)
        tr = read_tracks(path)
        n, fps = inp.num_frames, inp.fps
        if self.align == "frame_index":
            if abs(tr.fps - fps) > 0.01 * fps:
                raise GfvlaError(
                    f"{path}: tracks run at {tr.fps:.3f} fps, the video at {fps:.3f}; pass "
                    "align='timestamp' to resample them onto the video's frames"
                )
            frames = tr.frame_index - self.frame_offset
        elif self.align == "timestamp":
            if abs(tr.fps - fps) > 0.01 * fps:
                tr = resample_tracks(tr, fps)
            frames = np.round((tr.timestamp - self.time_offset_s) * fps).astype(np.int64)
        else:
            raise GfvlaError(f"tracks back-end: align={self.align!r}; use 'frame_index' or 'timestamp'")
        inside = (frames >= 0) & (frames < n)
        before, after = int((frames < -self.slack_frames).sum()), int((frames >= n + self.slack_frames).sum())
        if before or after or not inside.any():
            raise GfvlaError(
                f"{path}: frames {int(frames.min())}..{int(frames.max())} do not fit the video's "
                f"0..{n - 1} ({before} before, {after} after); check the file and the frame/time offset"
            )
        e = len(tr.entities)
        pos = np.full((n, e, 3), np.nan)
        ori = np.full((n, e, 3), np.nan)
        conf = np.zeros((n, e))
        rows = np.flatnonzero(inside)
        k = frames[rows]
        pos[k] = np.where(tr.valid[rows, :, None], tr.position[rows], np.nan)
        ori[k] = np.where(tr.valid[rows, :, None], tr.orientation[rows], np.nan)
        src_conf = tr.confidence if tr.confidence is not None else tr.valid.astype(float)
        conf[k] = np.where(tr.valid[rows], src_conf[rows], 0.0)
        notes = {
            "perception": self.name,
            "tracks": {"path": str(path), "align": self.align, "source_fps": float(tr.fps)},
        }
        return detections_from_arrays(list(tr.entities), fps, pos, ori, conf, str(path), notes=notes)
