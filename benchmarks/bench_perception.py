"""ArUco perception today against the code of an earlier revision: speed and accuracy on the same demos, one process.

The baseline's `conversion/gfvla_conversion/perception/{aruco,geometry,marker_depth}.py` are read from git
(`git show REV:...`) into a private package and run beside today's back-end, alternating within each repeat,
on the same demos (default: 2 recorded by `gfvla sim record-demos --task shape_cube`). Per variant: wall and
process CPU time per frame of `read_demo` (decoding, detection, pose and depth fits, fusion; both cameras)
and, against the demos' ground truth, the detection rate and the position and rotation errors over all
entity-frames. Prints `uptime` before and after; the ratio is the figure that survives a loaded machine.

    .venv/bin/python benchmarks/bench_perception.py [--baseline REV] [--demos DIR] [--repeats 3]
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _report import record
from bench_conversion import uptime

ROOT = Path(__file__).resolve().parents[1]
MODULES = ("geometry", "marker_depth", "aruco")  # in import order
DEFAULT_BASELINE = "bec3a67"  # the last revision before the batched marker maths and the two-pass detector


def baseline_backend(rev: str, folder: Path):
    """The aruco back-end class of revision `rev`, its own perception maths imported from a private package."""
    pkg = folder / "baseline_perception"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    present = []
    for name in MODULES:
        for folder_then in (
            "conversion/gfvla_conversion/perception",
            "conversion/perception",
        ):  # either layout
            shown = subprocess.run(
                ["git", "-C", str(ROOT), "show", f"{rev}:{folder_then}/{name}.py"],
                capture_output=True,
                text=True,
            )
            if shown.returncode == 0:
                present.append(name)
                (pkg / f"{name}.py").write_text(shown.stdout)
                break
    if "aruco" not in present:
        raise SystemExit(
            f"--baseline {rev}: git has no conversion/gfvla_conversion/perception/aruco.py there; "
            "give a revision of this repository"
        )
    for name in present:
        text = (pkg / f"{name}.py").read_text()
        for other in present:
            text = text.replace(f"gfvla_conversion.perception.{other}", f"baseline_perception.{other}")
        (pkg / f"{name}.py").write_text(text)
    sys.path.insert(0, str(folder))
    return importlib.import_module("baseline_perception.aruco").ArucoBackend


def record_demos(out: Path, task: str, episodes: int) -> Path:
    subprocess.run(
        [
            str(Path(sys.executable).with_name("gfvla")),
            "sim",
            "record-demos",
            "--task",
            task,
            "--episodes",
            str(episodes),
            "--out",
            str(out),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return out


def errors(episodes: list, demos: list[Path]) -> dict[str, float]:
    """Detection rate and pose errors over all entity-frames of `episodes` against their ground truth."""
    from scipy.spatial.transform import Rotation

    from gfvla_data.tracks import read_tracks

    found = total = 0
    dp, dr = [], []
    for ep, d in zip(episodes, demos):
        gt = read_tracks(d / "ground_truth" / "tracks.parquet")
        est = ep.tracks
        for g, name in enumerate(gt.names):
            j = est.names.index(name)
            truth = gt.valid[:, g]
            seen = est.valid[:, j] & truth
            found, total = found + int(seen.sum()), total + int(truth.sum())
            dp.append(np.linalg.norm(est.position[seen, j] - gt.position[seen, g], axis=1))
            r_est = Rotation.from_euler("xyz", est.orientation[seen, j])
            dr.append((r_est.inv() * Rotation.from_euler("xyz", gt.orientation[seen, g])).magnitude())
    p, r = 1000 * np.concatenate(dp), np.degrees(np.concatenate(dr))
    return {
        "detected": found,
        "frames": total,
        "pos_mean_mm": float(p.mean()),
        "pos_median_mm": float(np.median(p)),
        "pos_p90_mm": float(np.percentile(p, 90)),
        "rot_mean_deg": float(r.mean()),
        "rot_median_deg": float(np.median(r)),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--baseline", default=DEFAULT_BASELINE, help="git revision of the code to compare against"
    )
    ap.add_argument("--demos", type=Path, help="folder of demo folders (default: record 2 shape_cube demos)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    from gfvla_conversion.perception.aruco import ArucoBackend
    from gfvla_conversion.readers.demos import read_demo

    tmp = Path(tempfile.mkdtemp(prefix="bench_perc_"))
    print(f"before: {uptime()}", flush=True)
    try:
        Baseline = baseline_backend(args.baseline, tmp)
        src = args.demos or record_demos(tmp / "demos", "shape_cube", 2)
        demos = sorted(p for p in src.iterdir() if (p / "meta.json").exists())
        variants = {f"baseline {args.baseline}": Baseline, "today": ArucoBackend}
        for cls in variants.values():  # warm-up: imports, OpenCV's dictionaries
            read_demo(demos[0], cls())
        wall: dict[str, list[float]] = {k: [] for k in variants}
        cpu: dict[str, list[float]] = {k: [] for k in variants}
        quality: dict[str, dict] = {}
        frames, cameras = 0, []
        for r in range(args.repeats):
            for name, cls in variants.items():
                t0, c0 = time.perf_counter(), time.process_time()
                episodes = [read_demo(d, cls()) for d in demos]
                wall[name].append(time.perf_counter() - t0)
                cpu[name].append(time.process_time() - c0)
                frames = sum(ep.num_frames for ep in episodes)
                cameras = sorted({len(ep.cameras) for ep in episodes})
                quality[name] = errors(episodes, demos)
            times = ", ".join(f"{k} {wall[k][-1]:.1f} s wall / {cpu[k][-1]:.1f} s CPU" for k in variants)
            print(f"repeat {r}: {times} ({uptime()})", flush=True)
        print(
            f"\nperception (aruco, read_demo) of {len(demos)} demos, {frames} frames, "
            f"{'/'.join(map(str, cameras))} camera(s) each; medians of "
            f"{args.repeats}"
        )
        for name in variants:
            w, c, q = statistics.median(wall[name]), statistics.median(cpu[name]), quality[name]
            print(
                f"{name:18s}: {1000 * w / frames:6.1f} ms/frame wall, {1000 * c / frames:6.1f} ms/frame CPU; "
                f"detected {q['detected']}/{q['frames']} entity-frames ({q['detected'] / q['frames']:.2%}), "
                f"position error mean {q['pos_mean_mm']:.3f} / median {q['pos_median_mm']:.3f} / "
                f"p90 {q['pos_p90_mm']:.3f} mm, "
                f"rotation error mean {q['rot_mean_deg']:.3f} / median {q['rot_median_deg']:.3f} deg"
            )
        base, today = (list(variants)[0], "today")
        print(
            f"speed-up: {statistics.median(wall[base]) / statistics.median(wall[today]):.2f}x wall, "
            f"{statistics.median(cpu[base]) / statistics.median(cpu[today]):.2f}x CPU"
        )
        record(
            f"ArUco perception (`read_demo`) of {len(demos)} demos, {frames} frames: today against {base}",
            f"{statistics.median(cpu[base]) / statistics.median(cpu[today]):.2f}x less CPU, "
            f"{statistics.median(wall[base]) / statistics.median(wall[today]):.2f}x wall",
        )
        print(f"after: {uptime()}")
        return 0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
