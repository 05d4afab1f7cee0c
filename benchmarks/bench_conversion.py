"""Speed of `gfvla convert trials` against a plain LeRobot add_frame loop, and its scale-out.

Synthetic trial bags (tests/test_trials_bagmaker.py with two 240x320 JPEG cameras, 30 fps). Prints
(1) frames/s of the full conversion (read -> engine -> enriched shard -> aggregate_datasets), 1 worker, against a
    plain LeRobot loop in the same run that reads the same bags with the same reader and writes the same frames
    (state, action, both cameras) with the same encoder (h264 ultrafast) through create/add_frame/save_episode/
    finalize: the enrichment overhead, target <= 10 %;
(2) the speed-up of `--workers 2` over `--workers 1`, one encoder thread each, target >= 1.7x.
Exits 1 if a target is missed.

    .venv/bin/python benchmarks/bench_conversion.py [--bags 6] [--seconds 4]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
TOPIC_MAP = ROOT / "recipes" / "gfvla_sim_trials.yaml"


def make_bags(folder: Path, n: int, seconds: float) -> Path:
    import test_trials_bagmaker as tb

    tb.H, tb.W = 240, 320
    folder.mkdir(parents=True)
    for i in range(n):
        tb.write_trial(folder / f"t{i:03d}.mcap", duration=seconds + 0.01 * i)
    return folder


def plain_lerobot(bags: list[Path], out: Path, encoder_threads: int = 1) -> tuple[float, int]:
    """The baseline: same reader, same frames, same encoder; no engine, no gf columns, one dataset."""
    import numpy as np
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets import LeRobotDataset

    from gfvla_conversion.trials import read_trial

    t0 = time.perf_counter()
    ds = None
    frames = 0
    for b in bags:
        ep = read_trial(b, TOPIC_MAP)
        if ds is None:
            feats = {"observation.state": {"dtype": "float32", "shape": (14,), "names": None},
                     "action": {"dtype": "float32", "shape": (14,), "names": None}}
            for name, cam in ep.cameras.items():
                feats[f"observation.images.{name}"] = {"dtype": "video", "shape": (cam.height, cam.width, 3),
                                                       "names": ["height", "width", "channels"]}
            ds = LeRobotDataset.create("local/plain", fps=int(ep.fps), features=feats, root=out, use_videos=True,
                                       video_backend="pyav", encoder_threads=encoder_threads,
                                       rgb_encoder=RGBEncoderConfig(vcodec="h264", preset="ultrafast"))
        cams = {n: iter(c) for n, c in ep.cameras.items()}
        for t in range(ep.num_frames):
            row = {"observation.state": np.asarray(ep.state[t], np.float32),
                   "action": np.asarray(ep.action[t], np.float32), "task": ep.instruction or ""}
            for n in cams:
                row[f"observation.images.{n}"] = next(cams[n])
            ds.add_frame(row)
        ds.save_episode(parallel_encoding=False)
        frames += ep.num_frames
    ds.finalize()
    return time.perf_counter() - t0, frames


def gfvla_convert(bags: Path, out: Path, workers: int) -> tuple[float, int]:
    from gfvla_conversion.convert import ConvertOptions, convert

    t0 = time.perf_counter()
    s = convert(ConvertOptions("trials", [bags], out, topic_map=TOPIC_MAP, workers=workers, encoder_threads=1,
                               progress=False))
    return time.perf_counter() - t0, s.frames


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bags", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_conv_"))
    try:
        bags = make_bags(tmp / "bags", args.bags, args.seconds)
        files = sorted(bags.glob("*.mcap"))
        # warm-up: numba compilation and imports, excluded from every figure
        gfvla_convert(make_bags(tmp / "warm", 1, 1.0), tmp / "warm_out", 1)
        t_plain, n_plain = plain_lerobot(files, tmp / "plain")
        t1, n1 = gfvla_convert(bags, tmp / "w1", 1)
        t2, n2 = gfvla_convert(bags, tmp / "w2", 2)
        assert n1 == n2 == n_plain, (n1, n2, n_plain)
        overhead = t1 / t_plain - 1
        speedup = t1 / t2
        print(f"{args.bags} bags, {n1} frames, 2 cameras 240x320, h264 ultrafast, 1 encoder thread")
        print(f"plain LeRobot add_frame loop : {t_plain:6.1f} s  {n_plain / t_plain:7.1f} frames/s")
        print(f"gfvla convert, 1 worker      : {t1:6.1f} s  {n1 / t1:7.1f} frames/s   overhead {overhead:+.1%} "
              f"(target <= +10%)")
        print(f"gfvla convert, 2 workers     : {t2:6.1f} s  {n2 / t2:7.1f} frames/s   speed-up {speedup:.2f}x "
              f"(target >= 1.7x)")
        ok = overhead <= 0.10 and speedup >= 1.7
        print("OK" if ok else "TARGET MISSED")
        return 0 if ok else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
