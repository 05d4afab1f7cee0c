"""Training samples of a gfvla dataset through LeRobot's `LeRobotDataset`, with and without the plugin's change to
its delta-timestamp reads (`lerobot_policy_gfvla.lerobot_changes.dataset_reads`), in one process.

Per repeat, alternating: the same random `--samples` indices read with LeRobot's own code, then with the change
(the action chunk GF-VLA and ACT train on: 10 frames at the 5 Hz control rate), wall time per sample; the change's
one-time column read (per dataset reader) is timed apart. Every sample the change gives is checked against
LeRobot's own (keys, dtypes, values). The dataset is two expert trials of single_hand_move converted with
gfvla (cameras included: video decoding, which the change leaves alone, is part of a sample's time), or --dataset.
One CPU thread; medians over --repeats.

    .venv/bin/python benchmarks/bench_dataset_reads.py [--dataset DIR] [--samples 300] [--repeats 3]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import argparse
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

from _report import record
from bench_policy import make_dataset

CHUNK = {"action": [i / 5 for i in range(10)]}


def read(root: Path, indices: list[int]) -> tuple[list[dict], float, float]:
    """(samples, seconds of the first sample, seconds per sample of the others) through a fresh reader."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/bench", root=root, delta_timestamps=CHUNK)
    t0 = time.perf_counter()
    out = [ds[indices[0]]]
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    out += [ds[i] for i in indices[1:]]
    return out, first, (time.perf_counter() - t0) / (len(indices) - 1)


def same(a: list[dict], b: list[dict]) -> bool:
    import torch

    for x, y in zip(a, b, strict=True):
        if x.keys() != y.keys():
            return False
        for k in x:
            if isinstance(x[k], torch.Tensor):
                if x[k].dtype != y[k].dtype or not torch.equal(x[k], y[k]):
                    return False
            elif x[k] != y[k]:
                return False
    return True


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path)
    ap.add_argument("--samples", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from lerobot_policy_gfvla import lerobot_changes

    with tempfile.TemporaryDirectory(prefix="bench_reads_") as tmp:
        root = args.dataset or make_dataset(Path(tmp))
        from gfvla_dataset import DatasetFiles

        frames = DatasetFiles(root).info()["total_frames"]
        indices = random.Random(0).choices(range(frames), k=args.samples)
        own, changed, firsts = [], [], []
        for r in range(args.repeats):
            lerobot_changes.uninstall()
            theirs, _, t_own = read(root, indices)
            if not lerobot_changes.install():
                print("the change is not made under this LeRobot: nothing to compare")
                return 1
            ours, first, t_changed = read(root, indices)
            if not same(ours, theirs):
                print("the change's samples differ from LeRobot's own")
                return 1
            own.append(t_own)
            changed.append(t_changed)
            firsts.append(first)
            print(
                f"repeat {r}: LeRobot's own {1000 * t_own:.2f} ms/sample, changed {1000 * t_changed:.2f} ms/sample"
            )
        o, c = statistics.median(own), statistics.median(changed)
        print(
            f"\n{frames} frames, {args.samples} random samples with a 10-frame action chunk, medians of "
            f"{args.repeats}: LeRobot's own {1000 * o:.2f} ms/sample, with the change {1000 * c:.2f} ms/sample "
            f"({o / c:.1f}x); the change's first sample (reads the column) {1000 * statistics.median(firsts):.0f} "
            "ms; every sample equal to LeRobot's own"
        )
        record(
            "LeRobotDataset sample with a 10-frame action chunk (gfvla dataset, cameras), LeRobot's own / changed",
            f"{1000 * o:.2f} / {1000 * c:.2f} ms ({o / c:.1f}x)",
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
