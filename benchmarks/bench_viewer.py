"""Speed of the viewer's columnar logging against logging the same data frame by frame.

A synthetic two-hand demo (gfvla_reproduce.synthetic, 2 hands x 4 blocks), resampled to `--fps`, is analysed
by the engine and written as an enriched dataset without cameras (images are not part of this comparison). Its
series (`viewer.columns.episode_series`: state, action, curves, segmentation lanes, plan, world shapes, scene
graph, language) are sent to an in-memory recording
  (a) with `rr.send_columns`, one call per entity (what `gfvla view` does), and
  (b) with `rr.log` row by row, `Series.row(i)` rebuilding exactly the same components per frame.
Prints the median seconds of each over the repeats (interleaved, after a warm-up) and their ratio; the target
is >= 10x. Exits 1 if it is missed.

    .venv/bin/python benchmarks/bench_viewer.py [--fps 30] [--repeats 5]
"""

from __future__ import annotations

import argparse
import hashlib
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rerun as rr
from _report import record

TARGET = 10.0


def write_dataset(root: Path, fps: int) -> Path:
    from gfvla_conversion.common.episode import DUAL_ARM_NAMES, SourceEpisode
    from gfvla_conversion.common.schema import DatasetSpec, Roster
    from gfvla_conversion.write.writer import EnrichedDatasetWriter
    from gfvla_data.config import EngineConfig
    from gfvla_data.pipeline import analyze
    from gfvla_reproduce.synthetic import make_demo

    cfg = EngineConfig()
    demo = make_demo("two_hands", seed=0, fps=fps, noise_m=0.002, config=cfg)
    tr = demo.tracks
    t = tr.num_frames
    state = np.zeros((t, len(DUAL_ARM_NAMES)), np.float32)
    state[:, 0:3], state[:, 7:10] = tr.position[:, 0], tr.position[:, 1]
    ep = SourceEpisode(
        source=Path("synthetic_two_hands"),
        source_sha256=hashlib.sha256(b"two_hands").hexdigest(),
        kind="demo",
        fps=fps,
        timestamps=np.arange(t) / fps,
        instruction=demo.instruction,
        tracks=tr,
        state=state,
        action=np.roll(state, -1, axis=0),
        perception="tracks",
    )
    out = root / "two_hands"
    spec = DatasetSpec(
        roster=Roster.from_tracks(tr), fps=fps, vcodec="libsvtav1"
    )  # the codec it was measured with
    with EnrichedDatasetWriter(out, spec, engine_config=cfg) as w:
        w.add_episode(ep, analyze(tr, cfg, demo.instruction))
    return out


def columnar(series, ep) -> float:
    from gfvla_viewer.log_episode import time_columns

    rec = rr.RecordingStream("gfvla_bench")
    mem = rec.memory_recording()
    t0 = time.perf_counter()
    for s in series:
        for st in s.static:
            rec.log(s.path, st, static=True)
        rec.send_columns(s.path, indexes=time_columns(ep, s.rows), columns=s.columns())
    rec.flush()
    dt = time.perf_counter() - t0
    mem.drain_as_bytes()
    return dt


def row_by_row(series, ep) -> float:
    rec = rr.RecordingStream("gfvla_bench")
    mem = rec.memory_recording()
    t0 = time.perf_counter()
    for s in series:
        for st in s.static:
            rec.log(s.path, st, static=True)
        for i, r in enumerate(s.rows):
            rec.set_time("frame_index", sequence=int(ep.frame_index[r]))
            rec.set_time("timestamp", duration=float(ep.timestamp[r]))
            rec.log(s.path, s.row(i))
    rec.flush()
    dt = time.perf_counter() - t0
    mem.drain_as_bytes()
    return dt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fps", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    from gfvla_viewer.columns import episode_series
    from gfvla_viewer.reader import open_dataset, read_episode

    with tempfile.TemporaryDirectory() as d:
        ep = read_episode(open_dataset(write_dataset(Path(d), args.fps)), 0)
    series = episode_series(ep)
    rows = sum(len(s.rows) for s in series)
    columnar(series, ep), row_by_row(series, ep)  # warm-up
    cols, logs = [], []
    for _ in range(args.repeats):  # interleaved: both see the same machine load
        cols.append(columnar(series, ep))
        logs.append(row_by_row(series, ep))
    c, r = statistics.median(cols), statistics.median(logs)
    print(f"episode: {ep.num_frames} frames, {len(series)} entities, {rows} rows")
    print(
        f"send_columns: {c * 1e3:8.1f} ms   rr.log per frame: {r * 1e3:8.1f} ms   (medians of {args.repeats})"
    )
    print(f"ratio: {r / c:.1f}x (target >= {TARGET:g}x)")
    record(
        f"`rr.send_columns` against per-frame `rr.log`, {ep.num_frames} frames",
        f"{r / c:.1f}x faster",
        f">= {TARGET:g}x",
        r / c >= TARGET,
    )
    return 0 if r / c >= TARGET else 1


if __name__ == "__main__":
    sys.exit(main())
