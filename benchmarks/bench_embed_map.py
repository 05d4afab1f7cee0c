"""What LeRobot's per-episode `embed_images` map costs on gfvla's schema, against the plain loop's columns.

LeRobot 0.6.1's `DatasetWriter._save_episode_data` runs `embed_images` on every episode it saves: a row-by-row
`datasets` map that rebuilds the HF features from the Arrow schema once per row. For a video dataset it
changes nothing, but its cost grows with the number of columns, and gfvla's writer keeps it (LeRobot has no
supported way to skip it; `bench_conversion.py --only overhead` shows its share of a whole conversion). Here
it is timed alone on the rows of one converted trial (`gfvla convert trials` of a synthetic bag, two 240x320
cameras), over the columns gfvla's writer hands LeRobot (what was recorded; the engine's string and numeric
columns are written after `finalize`), over every column of gfvla's schema (what the map paid when they all
went through `add_frame`), and over the plain loop's columns only (state, action and LeRobot's defaults),
interleaved; medians of `--repeats`. No target: the figures are the cost.

    .venv/bin/python benchmarks/bench_embed_map.py [--seconds 8] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from _report import record

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
PLAIN_COLUMNS = (
    "observation.state",
    "action",
    "timestamp",
    "frame_index",
    "episode_index",
    "index",
    "task_index",
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=8.0, help="length of the converted trial")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    import datasets
    import pyarrow.parquet as pq
    from lerobot.datasets.feature_utils import get_hf_features_from_features
    from lerobot.datasets.io_utils import embed_images

    from fixtures import bagmaker
    from gfvla_conversion.run.convert import ConvertOptions, convert
    from gfvla_conversion.write.writer import lerobot_features
    from gfvla_dataset import DatasetFiles

    datasets.disable_progress_bars()
    with tempfile.TemporaryDirectory(prefix="bench_embed_") as folder:
        tmp = Path(folder)
        bagmaker.H, bagmaker.W = 240, 320
        (tmp / "bags").mkdir()
        bagmaker.write_trial(tmp / "bags" / "t0.mcap", duration=args.seconds)
        topic_map = ROOT / "recipes" / "gfvla_sim_trials.yaml"
        convert(
            ConvertOptions(
                "trials",
                [tmp / "bags"],
                tmp / "ds",
                topic_map=topic_map,
                workers=1,
                encoder_threads=1,
                progress=False,
            )
        )
        files = DatasetFiles(tmp / "ds")
        features = files.info()["features"]
        table = pq.read_table(files.data_files()[0])
        # What LeRobot's writer maps: its features as created (no language columns: those come after finalize).
        created = {k: v for k, v in features.items() if not k.startswith("language_")}
        mapped = [
            k for k in get_hf_features_from_features(lerobot_features(created)) if k in table.column_names
        ]
        with_strings = [k for k in get_hf_features_from_features(created) if k in table.column_names]
        plain = [k for k in mapped if k in PLAIN_COLUMNS]
        variants = {
            "gfvla": datasets.Dataset(table.select(mapped)),
            "strings": datasets.Dataset(table.select(with_strings)),
            "plain": datasets.Dataset(table.select(plain)),
        }
        times: dict[str, list[float]] = {k: [] for k in variants}
        print(f"before: load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPU(s)", flush=True)
        for _ in range(args.repeats):
            for name, ds in variants.items():
                t0 = time.perf_counter()
                embed_images(ds)
                times[name].append(time.perf_counter() - t0)
        m = {k: statistics.median(v) for k, v in times.items()}
        n = table.num_rows
        print(f"one episode, {n} frames; medians of {args.repeats}")
        for name, label in (
            ("gfvla", f"gfvla's {len(mapped)} columns"),
            ("strings", f"all {len(with_strings)} of the schema"),
            ("plain", f"the plain {len(plain)} columns"),
        ):
            print(f"embed_images over {label:22s}: {m[name]:6.3f} s  {1000 * m[name] / n:6.2f} ms/frame")
        print(
            f"ratio to plain: gfvla {m['gfvla'] / m['plain']:.1f}x, every column "
            f"{m['strings'] / m['plain']:.1f}x"
        )
        record(
            f"LeRobot's `embed_images` map, one episode of {n} frames: gfvla's columns against the plain ones",
            f"{1000 * m['gfvla'] / n:.2f} against {1000 * m['plain'] / n:.2f} ms/frame",
        )
        print(f"after: load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
