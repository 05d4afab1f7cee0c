"""Marker-free perception (`rgbd_blocks+aruco`) against ArUco on the same demonstrations, one process.

Records `--episodes` demos of `--task` twice with the same seeds: with block markers and `+no_markers` (the
motions and physics are the same; only the blocks' plates differ). Per repeat, alternating: `read_demo` of the
marked demos with `aruco` and of the marker-free demos with `rgbd_blocks+aruco` (decoding both RGB-D cameras,
perception, fusion), wall and process CPU time per frame. Then whole `convert()` runs of each set (perception,
the engine, LeRobot's writer and video encoding), alternating the two sets `--repeats` times, in frames per
second (medians; a single run moves with the machine by more than the difference measured), scored by `gfvla
score` (GRA, frame-exact GRA, TSA). Against the recordings' ground truth: detection rate, position error and the
objects' yaw error (folded by each object's symmetry) over every object entity-frame. `rgbd_blocks` alone
(objects only) is timed too. Prints the machine's load before and after; the ratios are the figures that
survive a loaded machine.

    .venv/bin/python benchmarks/bench_rgbd_blocks.py [--task spatial_next_to] [--episodes 2] [--repeats 3]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _report import record
from bench_conversion import quiet_native_logs, uptime


def record_demos(out: Path, task: str, episodes: int) -> list[Path]:
    subprocess.run(
        [str(Path(sys.executable).with_name("gfvla")), "sim", "record-demos", "--task", task]
        + ["--episodes", str(episodes), "--out", str(out)],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return sorted(p for p in out.iterdir() if (p / "meta.json").exists())


def object_errors(episodes: list, demos: list[Path]) -> dict[str, float]:
    """Detection rate, position and folded yaw errors over every object entity-frame against the truth."""
    from gfvla_conversion.perception.objects import read_objects
    from gfvla_data.tracks import read_tracks

    found = total = 0
    dp, dy = [], []
    for ep, d in zip(episodes, demos):
        gt = read_tracks(d / "ground_truth" / "tracks.parquet")
        symmetry = {o.entity: o.symmetry for o in read_objects(d / "objects.yaml").objects}
        est = ep.tracks
        for g, name in enumerate(gt.names):
            if name not in symmetry:
                continue  # hands: both variants take them from the palm markers
            j = est.names.index(name)
            truth = gt.valid[:, g]
            seen = est.valid[:, j] & truth
            found, total = found + int(seen.sum()), total + int(truth.sum())
            dp.append(np.linalg.norm(est.position[seen, j] - gt.position[seen, g], axis=1))
            period = 2 * np.pi / symmetry[name]
            diff = est.orientation[seen, j, 2] - gt.orientation[seen, g, 2]
            dy.append(np.abs((diff + period / 2) % period - period / 2))
    p, y = 1000 * np.concatenate(dp), np.degrees(np.concatenate(dy))
    return {
        "detected": found,
        "frames": total,
        "pos_median_mm": float(np.median(p)),
        "pos_p90_mm": float(np.percentile(p, 90)),
        "yaw_median_deg": float(np.median(y)),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="spatial_next_to")
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    from gfvla_conversion.check.quality import score_dataset
    from gfvla_conversion.readers.demos import read_demo
    from gfvla_conversion.run.convert import ConvertOptions, convert

    quiet_native_logs()

    tmp = Path(tempfile.mkdtemp(prefix="bench_rgbd_"))
    print(f"before: {uptime()}", flush=True)
    try:
        sets = {
            "aruco": (record_demos(tmp / "marked", args.task, args.episodes), "aruco"),
            "rgbd_blocks+aruco": (
                record_demos(tmp / "plain", f"{args.task}+no_markers", args.episodes),
                "rgbd_blocks+aruco",
            ),
        }
        # The objects alone (no hand back-end): what the marker-free part itself costs.
        timed = {**sets, "rgbd_blocks": (sets["rgbd_blocks+aruco"][0], "rgbd_blocks")}
        for demos, backend in timed.values():  # warm-up: imports, OpenCV's dictionaries
            read_demo(demos[0], backend)
        wall: dict[str, list[float]] = {k: [] for k in timed}
        cpu: dict[str, list[float]] = {k: [] for k in timed}
        quality: dict[str, dict] = {}
        frames = 0
        for r in range(args.repeats):
            for name, (demos, backend) in timed.items():
                t0, c0 = time.perf_counter(), time.process_time()
                episodes = [read_demo(d, backend) for d in demos]
                wall[name].append(time.perf_counter() - t0)
                cpu[name].append(time.process_time() - c0)
                frames = sum(ep.num_frames for ep in episodes)
                quality[name] = object_errors(episodes, demos)
            times = ", ".join(f"{k} {wall[k][-1]:.1f} s wall / {cpu[k][-1]:.1f} s CPU" for k in timed)
            print(f"repeat {r}: {times} ({uptime()})", flush=True)
        # Whole conversions, alternating the two sets `--repeats` times: a single run's rate moves with the
        # machine by more than the difference being measured.
        rates: dict[str, list[float]] = {k: [] for k in sets}
        scores: dict[str, list] = {}
        for r in range(args.repeats):
            for name, (demos, backend) in sets.items():
                out = tmp / f"ds_{name.replace('+', '_')}"
                shutil.rmtree(out, ignore_errors=True)
                t0 = time.perf_counter()
                done = convert(
                    ConvertOptions(
                        kind="demos", sources=demos, out=out, backend=backend, on_error="fail", progress=False
                    )
                )
                rates[name].append(frames / (time.perf_counter() - t0))
                scores[name] = score_dataset(done.out)
            print(
                f"conversion {r}: "
                + ", ".join(f"{k} {rates[k][-1]:.1f} frames/s" for k in sets)
                + f" ({uptime()})",
                flush=True,
            )
        conversion = {k: statistics.median(v) for k, v in rates.items()}
        print(
            f"\n{args.task}: {len(sets['aruco'][0])} demos, {frames} frames, two 640x480 RGB-D cameras; "
            f"read_demo medians of {args.repeats}; objects' entity-frames only"
        )
        for name in sets:
            w, c, q = statistics.median(wall[name]), statistics.median(cpu[name]), quality[name]
            print(
                f"{name:18s}: {1000 * w / frames:6.1f} ms/frame wall, {1000 * c / frames:6.1f} ms/frame CPU; "
                f"whole conversion {conversion[name]:5.1f} frames/s (median of {args.repeats}, "
                f"{min(rates[name]):.1f}-{max(rates[name]):.1f}); detected {q['detected']}/{q['frames']} "
                f"({q['detected'] / q['frames']:.2%}), position error median {q['pos_median_mm']:.2f} / "
                f"p90 {q['pos_p90_mm']:.2f} mm, yaw error median {q['yaw_median_deg']:.2f} deg; "
                f"GRA {np.mean([r.gra for r in scores[name]]):.3f}, frame-exact "
                f"{np.mean([r.gra_exact for r in scores[name]]):.3f}, TSA {np.mean([r.tsa for r in scores[name]]):.2f}"
            )
        w, c = statistics.median(wall["rgbd_blocks"]), statistics.median(cpu["rgbd_blocks"])
        print(
            f"{'rgbd_blocks':18s}: {1000 * w / frames:6.1f} ms/frame wall, {1000 * c / frames:6.1f} ms/frame CPU "
            "(objects only; the hands' aruco not run)"
        )
        ratio_wall = statistics.median(wall["aruco"]) / statistics.median(wall["rgbd_blocks+aruco"])
        ratio_cpu = statistics.median(cpu["aruco"]) / statistics.median(cpu["rgbd_blocks+aruco"])
        print(f"rgbd_blocks+aruco against aruco: {ratio_wall:.2f}x wall, {ratio_cpu:.2f}x CPU (>1: faster)")
        q = quality["rgbd_blocks+aruco"]
        met = (
            conversion["rgbd_blocks+aruco"] >= 30
            and q["detected"] / q["frames"] >= 0.95
            and q["pos_median_mm"] <= 10
        )
        record(
            f"Marker-free perception (`rgbd_blocks+aruco`) of {frames} frames against ArUco on the marked demos",
            f"{ratio_cpu:.2f}x ArUco's CPU speed, conversion {conversion['rgbd_blocks+aruco']:.0f} frames/s "
            f"(ArUco {conversion['aruco']:.0f}); detection {q['detected'] / q['frames']:.1%}, "
            f"position median {q['pos_median_mm']:.1f} mm",
            "conversion >= 30 frames/s, detection >= 95 %, position <= 10 mm",
            met,
        )
        print(f"after: {uptime()}")
        return 0 if met else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
