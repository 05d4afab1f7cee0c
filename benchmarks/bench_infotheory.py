"""Speed of the information features on one core.

Synthetic tracks: 2 hands x 10 objects at 30 fps, 1 s window, a few minutes of data. Prints
(1) frames/s of `compute_features` (all entropies, 20 hand-object MIs over 3 axes, distances, object-object
    distances and their entropies, trends), target >= 30,000, with the paper's literal rules (no smoothing, plain
    floor symbols) and with the shipped defaults (smoothing and dead-band symbols added);
(2) its speed-up over a naive per-window scipy/sklearn/numpy loop computing the same quantities (run on a subset of
    frames and extrapolated per frame), target >= 500x;
(3) the time ratio of a 120-sample window to a 15-sample window, target <= 1.5 (the kernels are O(T)).
Medians of several repeats after a warm-up run (numba compilation excluded). Exits 1 if a target is missed.

    .venv/bin/python benchmarks/bench_infotheory.py [--minutes 3] [--repeats 5] [--naive-frames 40]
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
import sys
import time

import numpy as np
import scipy.stats
from sklearn.metrics import mutual_info_score

from gfvla_data.config import EngineConfig
from gfvla_data.features import compute_features
from gfvla_data.tracks import Entity, Tracks, make_tracks

FPS = 30.0
TARGET_FPS = 30_000
TARGET_SPEEDUP = 500
TARGET_WINDOW_RATIO = 1.5


def synthetic_tracks(minutes: float, seed: int = 0) -> Tracks:
    """Hands wander, objects mostly rest with sensor noise and occasional moves; 2 % of samples masked."""
    rng = np.random.default_rng(seed)
    t_count = int(minutes * 60 * FPS)
    ents = [Entity(f"hand_{i}", "hand", "hand") for i in range(2)]
    ents += [Entity(f"object_{i}", "object", "block") for i in range(10)]
    start = rng.uniform(0.0, 0.6, size=(1, len(ents), 3))
    steps = rng.normal(0, 0.004, size=(t_count, len(ents), 3))
    steps[:, 2:] *= rng.random((t_count, 10, 1)) < 0.1
    pos = start + np.cumsum(steps, axis=0) + rng.normal(0, 0.001, size=(t_count, len(ents), 3))
    valid = rng.random((t_count, len(ents))) > 0.02
    return make_tracks(ents, pos, FPS, valid=valid)


def time_median(fn, repeats: int) -> float:
    fn()  # warm-up: compile or load the numba cache
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def time_interleaved(fn_a, fn_b, repeats: int) -> tuple[float, float]:
    """Medians of a and b timed alternately, so that load from other processes hits both alike."""
    fn_a()
    fn_b()
    times_a, times_b = [], []
    for _ in range(repeats):
        for fn, times in ((fn_a, times_a), (fn_b, times_b)):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
    return statistics.median(times_a), statistics.median(times_b)


def naive_frame(
    t: int,
    pos: np.ndarray,
    valid: np.ndarray,
    hands: list[int],
    objects: list[int],
    window: int,
    quantum: float,
    trend: int,
    mi_hist: np.ndarray,
    ent_hist: np.ndarray,
) -> None:
    """The same quantities for frame t, one window at a time with scipy/sklearn/numpy."""
    t_count = pos.shape[0]
    lo, hi = max(0, t - window // 2), min(t_count, t - window // 2 + window)
    q = np.floor(pos[lo:hi] / quantum)
    ok = valid[lo:hi]
    for e in range(pos.shape[1]):
        for a in range(3):
            v = q[ok[:, e], e, a]
            scipy.stats.entropy(np.unique(v, return_counts=True)[1])
    for h in hands:
        for o in objects:
            both = ok[:, h] & ok[:, o]
            for a in range(3):
                mutual_info_score(q[both, h, a], q[both, o, a])
            d = np.linalg.norm(pos[lo:hi, h] - pos[lo:hi, o], axis=1)[both]
            d.mean()
            v = mi_hist[max(0, t - trend + 1) : t + 1, h, o]
            v = v[np.isfinite(v)]
            _ = np.sum(np.diff(v) < 0) > (len(v) - 1) / 2  # the trend test (timed, result unused)
    for i, a in enumerate(objects):
        for b in objects[i + 1 :]:
            both = ok[:, a] & ok[:, b]
            d = np.linalg.norm(pos[lo:hi, a] - pos[lo:hi, b], axis=1)[both]
            d.mean()
            scipy.stats.entropy(np.unique(np.floor(d / quantum), return_counts=True)[1])
            v = ent_hist[max(0, t - trend + 1) : t + 1, i]
            v = v[np.isfinite(v)]
            _ = np.sum(np.diff(v) < 0) > (len(v) - 1) / 2  # the trend test (timed, result unused)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=3.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--naive-frames", type=int, default=40)
    args = parser.parse_args()

    tracks = synthetic_tracks(args.minutes)
    t_count = tracks.num_frames
    # The paper's literal rules (no smoothing, plain floor symbols, no rigid-coupling entropies): exactly what
    # the naive loop computes.
    cfg = EngineConfig(window_s=1.0, smoothing_samples=1, deadband_m=0.0, rigid_coupling=False)
    feats = compute_features(tracks, cfg)

    fast = time_median(lambda: compute_features(tracks, cfg), args.repeats)
    fast_per_frame = fast / t_count
    # The shipped defaults add position smoothing, dead-band symbols and the hand-object offset entropies on top.
    defaults = EngineConfig()
    t_defaults = time_median(lambda: compute_features(tracks, defaults), args.repeats)

    # Naive loop on evenly spaced frames (interior and ends alike), extrapolated per frame.
    pos, valid = np.nan_to_num(tracks.position), tracks.valid
    window = cfg.window_samples(FPS)
    frames = np.linspace(0, t_count - 1, args.naive_frames).astype(int)
    # Trend inputs, indexed by entity: hands are entities 0-1 and objects 2-11 here.
    mi_hist = np.zeros((t_count, len(tracks.entities), len(tracks.entities)))
    mi_hist[:, :2, 2:] = feats.ho_mi
    iu, ju = np.triu_indices(10, k=1)
    ent_hist = feats.oo_distance_entropy[:, iu, ju]

    def naive() -> None:
        for t in frames:
            naive_frame(
                int(t),
                pos,
                valid,
                tracks.hands,
                tracks.objects,
                window,
                cfg.quantum_m,
                cfg.trend_samples,
                mi_hist,
                ent_hist,
            )

    naive_per_frame = time_median(naive, max(1, args.repeats // 2)) / len(frames)

    short = dataclasses.replace(cfg, window_s=15 / FPS)
    long = dataclasses.replace(cfg, window_s=120 / FPS)
    assert short.window_samples(FPS) == 15 and long.window_samples(FPS) == 120
    t_short, t_long = time_interleaved(
        lambda: compute_features(tracks, short), lambda: compute_features(tracks, long), 2 * args.repeats
    )

    frames_per_s = 1.0 / fast_per_frame
    speedup = naive_per_frame / fast_per_frame
    window_ratio = t_long / t_short
    print(
        f"bench_infotheory: {t_count} frames ({args.minutes:g} min at {FPS:g} fps), 2 hands x 10 objects, "
        f"medians of {args.repeats}, NUMBA_NUM_THREADS=1"
    )
    print(f"{'measurement':<44}{'time':>14}")
    print(f"{'compute_features, window 30 (literal rules)':<44}{fast * 1e3:>11.1f} ms")
    print(f"{'compute_features, window 30 (defaults)':<44}{t_defaults * 1e3:>11.1f} ms")
    print(f"{'naive scipy/sklearn loop, per frame':<44}{naive_per_frame * 1e3:>11.3f} ms")
    print(f"{'compute_features, window 15':<44}{t_short * 1e3:>11.1f} ms")
    print(f"{'compute_features, window 120':<44}{t_long * 1e3:>11.1f} ms")
    checks = [
        ("frames/s of compute_features", frames_per_s, f">= {TARGET_FPS:,}", frames_per_s >= TARGET_FPS),
        (
            "frames/s of compute_features, defaults",
            t_count / t_defaults,
            f">= {TARGET_FPS:,}",
            t_count / t_defaults >= TARGET_FPS,
        ),
        ("speed-up over naive loop", speedup, f">= {TARGET_SPEEDUP}x", speedup >= TARGET_SPEEDUP),
        (
            "time ratio window 120 / window 15",
            window_ratio,
            f"<= {TARGET_WINDOW_RATIO}",
            window_ratio <= TARGET_WINDOW_RATIO,
        ),
    ]
    for name, value, target, ok in checks:
        print(f"{name:<44}{value:>14,.2f}  target {target:<10} {'ok' if ok else 'MISSED'}")
        record(f"{name} (2 hands x 10 objects, one core)", f"{value:,.2f}", target, ok)
    return 0 if all(ok for *_, ok in checks) else 1


if __name__ == "__main__":
    sys.exit(main())
