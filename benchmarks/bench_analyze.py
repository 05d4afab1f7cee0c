"""Speed of the whole engine (`pipeline.analyze`) on one core, and what boundary refinement costs.

Tracks: the synthetic `busy_table` demo (2 hands x 10 blocks at 30 fps, two minutes of both hands moving
blocks between spots: about 60 pick-and-place subtasks, so refinement has some 300 boundaries to place), 2 mm
noise and 2 % of entity-frames masked; 1 s window. Prints
(1) frames/s of `analyze` with the defaults: features, state machine, boundary refinement, segmentation and plan
    (scene graphs are built per frame when read, see `gfvla_data.graphs.FrameGraphs`), target >= 30,000;
(2) the same with every scene graph also built (what writing them out adds before serialisation), for
reference; (3) the time ratio of `analyze` with and without boundary refinement (`refine_boundaries=False`) and with and
    without the rigid-coupling check, measured in the same process;
(4) `compute_features` alone on the same tracks and its share of `analyze` (a ratio that load from other processes
    barely changes, to compare with `bench_infotheory.py`'s absolute figure);
(5) the online engine as a stream (`gfvla_data.online.OnlineEngine.push`, one frame in, that frame's relations
    and edge MI out), frames/s, target >= 30,000, and the same with each frame's `SceneGraph` built; the per-frame
    cost of the stream's last 600 frames over its first 600 (1.0: independent of the episode's length); and
    `analyze` with the online engine (the batch causal run).
Medians of several rounds (each times every measurement once, so that load from other processes hits all
alike) after a warm-up round (numba compilation excluded). Exits 1 if the target is missed.

    .venv/bin/python benchmarks/bench_analyze.py [--repeats 9]
"""

from __future__ import annotations

import os

from _report import record

# One core, set before numba/numpy load their thread pools.
for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import dataclasses
import statistics
import time

from gfvla_data.config import EngineConfig  # noqa: E402
from gfvla_data.features import compute_features  # noqa: E402
from gfvla_data.online import OnlineEngine, online_config  # noqa: E402
from gfvla_data.pipeline import analyze  # noqa: E402
from gfvla_reproduce.synthetic import make_demo  # noqa: E402

TARGET_FPS = 30_000


def time_rounds(calls: dict, repeats: int) -> dict[str, float]:
    """Median time of each call, timed in `repeats` rounds of one call each (after a warm-up round)."""
    for fn in calls.values():
        fn()  # warm-up: compile or load the numba cache
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=9, help="timed rounds (default 9)")
    args = p.parse_args(argv)
    tracks = make_demo("busy_table", seed=0, noise_m=0.002, drop_rate=0.02).tracks
    frames = tracks.num_frames
    cfg = EngineConfig()

    def run(config: EngineConfig, graphs: bool = False):
        def call():
            a = analyze(tracks, config)
            if graphs:
                for _ in a.graphs:
                    pass

        return call

    # Timed in rounds, one call of each per round, so that load from other processes hits all alike.
    calls = {
        "default": run(cfg),
        "graphs": run(cfg, graphs=True),
        "unrefined": run(dataclasses.replace(cfg, refine_boundaries=False)),
        "no_rigid": run(dataclasses.replace(cfg, rigid_coupling=False)),
        "features": lambda: compute_features(tracks, cfg),
    }
    online = online_config()

    def stream(graphs: bool = False, spans: list | None = None):
        def call():
            engine = OnlineEngine(tracks.entities, tracks.fps, online)
            pos, rot, valid = tracks.position, tracks.orientation, tracks.valid
            marks = [0, 600, frames - 600, frames]
            stamps = []
            for t in range(frames):
                if t in marks:
                    stamps.append(time.perf_counter())
                f = engine.push(pos[t], rot[t], valid[t])
                if graphs:
                    engine.graph(f)
            stamps.append(time.perf_counter())
            if spans is not None:
                spans.append((stamps[1] - stamps[0]) and (stamps[3] - stamps[2]) / (stamps[1] - stamps[0]))

        return call

    spans: list[float] = []
    calls["stream"] = stream(spans=spans)
    calls["stream_graphs"] = stream(graphs=True)
    calls["online_batch"] = run(online)
    medians = time_rounds(calls, args.repeats)
    t_default, t_graphs, t_unrefined, t_no_rigid, t_features = (
        medians[k] for k in ("default", "graphs", "unrefined", "no_rigid", "features")
    )
    fps = frames / t_default
    a = analyze(tracks, cfg)
    print(
        f"tracks: {frames} frames, 2 hands x 10 objects, {len(a.segmentation.subtasks)} subtasks, "
        f"{len(a.segmentation.primitives)} primitives"
    )
    print(f"(1) analyze, defaults:                  {fps:12,.0f} frames/s  (target >= {TARGET_FPS:,})")
    print(f"(2) analyze + every scene graph built:  {frames / t_graphs:12,.0f} frames/s")
    print(f"(3) time with / without refinement:     {t_default / t_unrefined:12.2f}x")
    print(f"    time with / without rigid check:    {t_default / t_no_rigid:12.2f}x")
    print(
        f"(4) compute_features alone:             {frames / t_features:12,.0f} frames/s, "
        f"{t_features / t_default:.0%} of analyze"
    )
    stream_fps = frames / medians["stream"]
    print(f"(5) online stream, push per frame:      {stream_fps:12,.0f} frames/s  (target >= {TARGET_FPS:,})")
    print(f"    its rate / analyze's (same run):     {stream_fps / fps:12.2f}x")
    print(f"    + each frame's SceneGraph built:    {frames / medians['stream_graphs']:12,.0f} frames/s")
    print(f"    last 600 / first 600 frames' time:  {statistics.median(spans):12.2f}x")
    print(f"    analyze with the online engine:     {frames / medians['online_batch']:12,.0f} frames/s")
    ok = fps >= TARGET_FPS and stream_fps >= TARGET_FPS
    print("targets met" if ok else "TARGET MISSED")
    record(
        "`analyze`, defaults, busy_table (2 hands x 10 blocks), one core",
        f"{fps:,.0f} frames/s",
        f">= {TARGET_FPS:,}",
        ok,
    )
    record("time with / without boundary refinement", f"{t_default / t_unrefined:.2f}x")
    record("`analyze` + every scene graph built", f"{frames / t_graphs:,.0f} frames/s")
    record(
        "online engine as a stream (`OnlineEngine.push`), busy_table, one core",
        f"{stream_fps:,.0f} frames/s",
        f">= {TARGET_FPS:,}",
        stream_fps >= TARGET_FPS,
    )
    record("stream's rate / `analyze`'s, same run", f"{stream_fps / fps:.2f}x")
    record("stream: last 600 / first 600 frames' time", f"{statistics.median(spans):.2f}x")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
