"""Speed of `gfvla convert trials` against a plain LeRobot add_frame loop, and its scale-out.

Synthetic trial bags (tests/fixtures/bagmaker.py with two 240x320 JPEG cameras, 30 fps; default 8 bags x 8 s).
Every figure is the median of `--repeats` runs, each variant run back to back inside a repeat (in this process
for (a); as `gfvla` commands started from it for (b)):

(a) overhead of `gfvla convert`, 1 worker, over the baseline: a plain LeRobot loop that reads the same bags with
    the same reader and writes the same frames (state, action, both cameras) with the same encoder (h264
    ultrafast, 1 encoder thread) through create/add_frame/save_episode/finalize, into one dataset. Target <= +10 %.
    The target's baseline is the loop with gfvla's encoder settings, encoder-side image statistics included
    (`gfvla_conversion.lerobot_changes.image_stats`: LeRobot's per-frame statistics in one compiled pass, the
same numbers), and
    so is the RGB frames' hand-over to PyAV without PIL (`gfvla_conversion.lerobot_changes.rgb_handover`, the
same bytes). Beside
    it: the strictest baseline, which also skips LeRobot's per-episode `embed_images` map where it changes nothing
    (`gfvla_conversion.lerobot_changes.embed_noop`, as gfvla's writer does), so that both run the same LeRobot
code; and the loop as
    LeRobot ships it ("plain").
    Split into its parts, each measured on its own:
      engine      analyze() of every episode's tracks (entropy, MI, relations, segmentation, plan, graphs)
      gf columns  EnrichedDatasetWriter with the analyses precomputed minus the strictest loop (the gf.* and
                  scene-graph columns and their statistics, the rewrite after finalize that adds them with the
                  string columns and language rows, episode columns)
      rest        convert minus both: pre-scan, run plan, manifest, the final quick validation, renames
    plus the final validation alone (quick, what convert runs; and full, for reference).
(b) speed-up of `--workers 2` over `--workers 1`, one encoder thread each, as the `gfvla convert` command in
    fresh interpreters (as users run it), on workloads of `--scale-bags` (default 16 and 32 bags x 8 s). Each run
    has a fixed cost (interpreter start, LeRobot's import: torch, torchvision, HF datasets; planning, the final
    checks, exit) that two workers cannot split; it is printed (from a 1-bag run) with the speed-up it allows, and
    so is what two workers add on top (the child's start, waiting for the slower rank, the aggregation). Target
    >= 1.7x on the largest workload (needs 2 idle cores: the load average is printed with every repeat).
(c) demos in real time: `gfvla convert demos` of simulated demonstrations (`gfvla sim record-demos`, default
    `--demo-task shape_cube`, 2 episodes, two RGB-D cameras at 640x480, ArUco back-end). Frames/s of the command
    as a user runs it (a fresh interpreter, imports included; target >= 30), and, in this process, the conversion
    with today's settings against the previous ones (temporary PNGs and LeRobot's batch encoding, x265 `medium`
    for the lossless depth, one camera at a time in perception, every frame decoded again for the writer), back to
    back in each repeat: the ratio is the figure that survives a loaded machine. The depth videos' size at each
    preset is printed (the preset's cost), and the process CPU time per frame of today's settings, with the
    frames/s it allows on the machine's cores at best.
(d) trials against the code of a reference commit (`--baseline-commit`, default 68fb969; target >= 2x):
    `gfvla convert trials` of `--trials-bags` (default 4) bags x `--seconds` as a user runs it (fresh interpreters,
    default options), the reference tree (exported with `git archive` into a temporary folder, run with this
.venv) beside today's, back to
    back in each repeat; wall and CPU (user+sys of the command, its children included) medians, and their ratios.
    Skipped with a note when git or the commit is not available (a source archive without history).
(e) encoding modes for trials: `gfvla_conversion.run.convert` of `--trials-bags` bags in this process with LeRobot's
    streaming encoder (the default) and with its batch encoding (temporary PNGs), back to back in each repeat; wall
    and process CPU medians. No target: it is the measurement behind the default
(`conversion/gfvla_conversion/write/encoding.py`).

Prints `uptime` before and after: on a shared machine the ratios move with the load. Exits 1 if a target is missed.

    .venv/bin/python benchmarks/bench_conversion.py [--bags 8] [--scale-bags 16,32] [--seconds 8] [--repeats 3]
                                                    [--only overhead|scaling|demos|trials|encoding]
                                                    [--demos DIR]
                                                    [--trials-bags 4] [--baseline-commit 68fb969]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _report import record

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
TOPIC_MAP = ROOT / "recipes" / "gfvla_sim_trials.yaml"


def make_bags(folder: Path, n: int, seconds: float) -> Path:
    from fixtures import bagmaker as tb

    tb.H, tb.W = 240, 320
    folder.mkdir(parents=True)
    for i in range(n):
        tb.write_trial(folder / f"t{i:03d}.mcap", duration=seconds + 0.01 * i)
    return folder


def plain_lerobot(
    bags: list[Path],
    out: Path,
    encoder_threads: int = 1,
    skip_embed: bool = False,
    streaming: bool = True,
    compiled_stats: bool = False,
) -> tuple[float, int]:
    """The baseline: same reader, same frames, same encoder settings (h264 ultrafast, LeRobot's streaming
    encoder fed without dropping frames, as our writer does); no engine, no gf columns, one dataset.
    `skip_embed`: LeRobot's per-episode `embed_images` map skipped where it changes nothing, as in a gfvla
    conversion (`gfvla_conversion.lerobot_changes.embed_noop`); otherwise LeRobot's map as shipped.
    `compiled_stats`: gfvla's encoder settings, as a gfvla conversion has them: the encoder threads' image
    statistics computed by `gfvla_conversion.lerobot_changes.image_stats` (same numbers) instead of LeRobot's
    own class, and RGB frames handed to PyAV without PIL (`gfvla_conversion.lerobot_changes.rgb_handover`,
    same bytes) instead of through it. Both through the switch a conversion uses
    (`lerobot_changes.installed`); outside it, LeRobot's own parts."""
    from gfvla_conversion import lerobot_changes

    changes = (("image_stats", "rgb_handover") if compiled_stats else ()) + (
        ("embed_noop",) if skip_embed else ()
    )
    with lerobot_changes.installed(only=changes):
        return _plain_loop(bags, out, encoder_threads, streaming)


def _plain_loop(bags: list[Path], out: Path, encoder_threads: int, streaming: bool) -> tuple[float, int]:
    import numpy as np
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets import LeRobotDataset

    from gfvla_conversion.lerobot_changes.streaming_encoder import wait_for_encoders
    from gfvla_conversion.readers.trials import read_trial

    t0 = time.perf_counter()
    ds = None
    frames = 0
    for b in bags:
        ep = read_trial(b, TOPIC_MAP)
        if ds is None:
            feats = {
                "observation.state": {"dtype": "float32", "shape": (14,), "names": None},
                "action": {"dtype": "float32", "shape": (14,), "names": None},
            }
            for name, cam in ep.cameras.items():
                feats[f"observation.images.{name}"] = {
                    "dtype": "video",
                    "shape": (cam.height, cam.width, 3),
                    "names": ["height", "width", "channels"],
                }
            ds = LeRobotDataset.create(
                "local/plain",
                fps=int(ep.fps),
                features=feats,
                root=out,
                use_videos=True,
                video_backend="pyav",
                encoder_threads=encoder_threads,
                rgb_encoder=RGBEncoderConfig(vcodec="h264", preset="ultrafast"),
                streaming_encoding=streaming,
            )
        cams = {n: iter(c) for n, c in ep.cameras.items()}
        for t in range(ep.num_frames):
            row = {
                "observation.state": np.asarray(ep.state[t], np.float32),
                "action": np.asarray(ep.action[t], np.float32),
                "task": ep.instruction or "",
            }
            for n in cams:
                row[f"observation.images.{n}"] = next(cams[n])
            wait_for_encoders(ds)
            ds.add_frame(row)
        ds.save_episode(parallel_encoding=False)
        frames += ep.num_frames
    ds.finalize()
    return time.perf_counter() - t0, frames


def engine_only(bags: list[Path]) -> tuple[float, list]:
    """Seconds spent in analyze() alone (the reader's output prepared outside the clock)."""
    from gfvla_conversion.readers.trials import read_trial
    from gfvla_data.config import EngineConfig
    from gfvla_data.pipeline import analyze

    cfg = EngineConfig()
    total, out = 0.0, []
    for b in bags:
        ep = read_trial(b, TOPIC_MAP)
        t0 = time.perf_counter()
        a = analyze(ep.tracks, cfg, ep.instruction)
        total += time.perf_counter() - t0
        out.append(a)
    return total, out


def writer_precomputed(bags: list[Path], analyses: list, out: Path, spec) -> float:
    """Read + EnrichedDatasetWriter (all gf columns) with the engine's analyses computed beforehand."""
    from gfvla_conversion.readers.trials import read_trial
    from gfvla_conversion.write.writer import EnrichedDatasetWriter
    from gfvla_data.config import EngineConfig

    t0 = time.perf_counter()
    with EnrichedDatasetWriter(out, spec, engine_config=EngineConfig(), encoder_threads=1) as w:
        for b, a in zip(bags, analyses):
            w.add_episode(read_trial(b, TOPIC_MAP), a)
    return time.perf_counter() - t0


def gfvla_convert(bags: Path, out: Path, workers: int) -> tuple[float, int]:
    from gfvla_conversion.run.convert import ConvertOptions, convert

    t0 = time.perf_counter()
    s = convert(
        ConvertOptions(
            "trials", [bags], out, topic_map=TOPIC_MAP, workers=workers, encoder_threads=1, progress=False
        )
    )
    return time.perf_counter() - t0, s.frames


def gfvla_cli(bags: Path, out: Path, workers: int) -> tuple[float, float]:
    """`gfvla convert trials` as a user runs it: a fresh interpreter that pays its own imports (so does each
    of the 2-worker run's worker processes); (wall s, CPU s of the command and its worker processes)."""
    cmd = [
        str(Path(sys.executable).with_name("gfvla")),
        "convert",
        "trials",
        str(bags),
        "--out",
        str(out),
        "--map",
        str(TOPIC_MAP),
        "--workers",
        str(workers),
        "--encoder-threads",
        "1",
        "--no-progress",
    ]
    return timed_command(cmd)


def validation(root: Path, level: str) -> float:
    from gfvla_conversion.check.validate import has_errors, validate_dataset

    t0 = time.perf_counter()
    findings = validate_dataset(root, check_videos=False, level=level)
    dt = time.perf_counter() - t0
    assert not has_errors(findings), findings[:3]
    return dt


def quiet_native_logs() -> None:
    """The console as `gfvla` keeps it: FFmpeg, x264/x265 and the datasets progress bars print only errors, in
    every variant (the plain loop included) and in the commands started from here."""
    import av.logging
    import datasets

    from gfvla_cli.console import configure_native_logs

    configure_native_logs(verbose=False)
    av.logging.set_libav_level(av.logging.ERROR)
    datasets.disable_progress_bars()


def uptime() -> str:
    la = os.getloadavg()
    return f"load average {la[0]:.2f} {la[1]:.2f} {la[2]:.2f} on {os.cpu_count()} CPU(s)"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bags", type=int, default=8, help="bags of the overhead measurement (a)")
    ap.add_argument(
        "--scale-bags",
        default="16,32",
        help="comma-separated workload sizes (bags) of the 2-worker measurement (b); target on the largest",
    )
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", choices=("overhead", "scaling", "demos", "trials", "encoding"))
    ap.add_argument(
        "--trials-bags", type=int, default=4, help="bags of the trials A/B against the old code (d)"
    )
    ap.add_argument("--baseline-commit", default="68fb969", help="the old code of (d)")
    ap.add_argument(
        "--demos",
        type=Path,
        default=None,
        help="(c): demo folders to convert (default: record --demo-episodes of --demo-task)",
    )
    ap.add_argument("--demo-task", default="shape_cube")
    ap.add_argument("--demo-episodes", type=int, default=2)
    args = ap.parse_args()
    quiet_native_logs()
    tmp = Path(tempfile.mkdtemp(prefix="bench_conv_"))
    print(f"before: {uptime()}", flush=True)
    ok = True
    try:
        # warm-up: numba compilation and imports, excluded from every figure
        gfvla_convert(make_bags(tmp / "warm", 1, 1.0), tmp / "warm_out", 1)
        if args.only in (None, "overhead"):
            ok &= overhead(tmp, args)
        if args.only in (None, "scaling"):
            ok &= scaling(tmp, args)
        if args.only in (None, "demos"):
            ok &= demos(tmp, args)
        if args.only in (None, "trials"):
            ok &= trials_ab(tmp, args)
        if args.only in (None, "encoding"):
            encoding_modes(tmp, args)
        print(f"after: {uptime()}")
        print("OK" if ok else "TARGET MISSED")
        return 0 if ok else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def overhead(tmp: Path, args) -> bool:
    bags = make_bags(tmp / "bags", args.bags, args.seconds)
    files = sorted(bags.glob("*.mcap"))
    keys = ("plain", "plain_stats", "plain_skip", "engine", "writer", "w1", "vquick", "vfull")
    rows: dict[str, list[float]] = {k: [] for k in keys}
    frames = None
    for r in range(args.repeats):
        t_plain, n_plain = plain_lerobot(files, tmp / f"plain{r}")
        t_stats, _ = plain_lerobot(files, tmp / f"plainstats{r}", compiled_stats=True)
        t_skip, _ = plain_lerobot(files, tmp / f"plainskip{r}", skip_embed=True, compiled_stats=True)
        t_engine, analyses = engine_only(files)
        t1, n1 = gfvla_convert(bags, tmp / f"w1_{r}", 1)
        spec = _spec_of(tmp / f"w1_{r}")
        t_writer = writer_precomputed(files, analyses, tmp / f"writer{r}", spec)
        assert n1 == n_plain, (n1, n_plain)
        frames = n1
        vq, vf = validation(tmp / f"w1_{r}", "quick"), validation(tmp / f"w1_{r}", "full")
        for k, v in zip(keys, (t_plain, t_stats, t_skip, t_engine, t_writer, t1, vq, vf)):
            rows[k].append(v)
        print(
            f"repeat {r}: plain {t_plain:.1f} s, plain+gfvla's encoders {t_stats:.1f} s, plain+gfvla's "
            f"encoders+skip {t_skip:.1f} s, engine {t_engine:.1f} s, "
            f"writer {t_writer:.1f} s, convert x1 {t1:.1f} s, "
            f"validate quick {vq:.2f} s / full {vf:.2f} s "
            f"({uptime()})",
            flush=True,
        )
        for p in tmp.glob(f"*{r}"):
            shutil.rmtree(p, ignore_errors=True)
    m = {k: statistics.median(v) for k, v in rows.items()}
    over = m["w1"] / m["plain_stats"] - 1  # the target's baseline: the loop with the same encoder-side code
    over_strict = m["w1"] / m["plain_skip"] - 1  # and with the embed map skipped as gfvla's writer skips it
    over_shipped = m["w1"] / m["plain"] - 1
    gf_cols = m["writer"] - m["plain_skip"]
    rest = m["w1"] - m["writer"] - m["engine"]
    print(
        f"\n(a) {args.bags} bags x {args.seconds:g} s, {frames} frames, 2 cameras 240x320, h264 ultrafast, "
        f"1 encoder thread; medians of {args.repeats}"
    )
    print(
        f"plain LeRobot add_frame loop : {m['plain']:6.1f} s  {frames / m['plain']:7.1f} frames/s   (LeRobot "
        "as "
        f"shipped)"
    )
    print(
        f"  same, gfvla's encoders     : {m['plain_stats']:6.1f} s  {frames / m['plain_stats']:7.1f} "
        "frames/s   "
        "(compiled image statistics, RGB hand-over without PIL; same numbers and bytes: the loop with "
        "gfvla's "
        f"encoder settings)"
    )
    print(
        f"  same, embed map skipped    : {m['plain_skip']:6.1f} s  {frames / m['plain_skip']:7.1f} frames/s  "
        " "
        f"(and the no-op embed map skipped, as gfvla's writer skips it: the strictest baseline)"
    )
    print(
        f"gfvla convert, 1 worker      : {m['w1']:6.1f} s  {frames / m['w1']:7.1f} frames/s   overhead "
        f"{over:+.1%} vs plain with the same encoder settings (target <= +10%); {over_strict:+.1%} vs plain "
        "with "
        f"the embed map skipped too (strict); {over_shipped:+.1%} vs plain as shipped"
    )
    print(
        f"  engine (analyze)           : {m['engine']:6.2f} s  {m['engine'] / m['plain_skip']:+.1%} of the "
        "strict loop"
    )
    print(
        f"  gf columns (writer-strict) : {gf_cols:6.2f} s  {gf_cols / m['plain_skip']:+.1%} of the strict "
        "loop"
    )
    print(f"  rest (scan, plan, checks)  : {rest:6.2f} s  {rest / m['plain_skip']:+.1%} of the strict loop")
    print(
        f"  final validation quick     : {m['vquick']:6.2f} s  (full, not run by convert: {m['vfull']:.2f} s)",
        flush=True,
    )
    record(
        f"(a) `gfvla convert trials`, 1 worker, against a plain LeRobot add_frame loop with the same encoder "
        f"settings ({args.bags} bags x {args.seconds:g} s, {frames} frames)",
        f"{over:+.1%} wall",
        "<= +10 %",
        over <= 0.10,
    )
    record("(a) the same against the strictest loop (embed map skipped too)", f"{over_strict:+.1%} wall")
    return over <= 0.10


def record_demos(out: Path, task: str, episodes: int) -> Path:
    import subprocess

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


def convert_demos(demos: Path, out: Path, previous: bool) -> tuple[float, int, float]:
    """In this process: today's settings, or the previous ones (`previous`); (wall s, frames, CPU s of every
    thread of the process)."""
    from gfvla_conversion.readers.demo_frames import FRAME_BUDGET
    from gfvla_conversion.run.convert import ConvertOptions, convert
    from gfvla_conversion.write.encoding import EncodingOptions

    enc = (
        EncodingOptions(streaming=False, depth_preset="medium", depth_ctu=None, depth_rd=None)
        if previous
        else EncodingOptions()
    )
    backend = {"aruco": {"threads": 1}} if previous else {}
    limit = FRAME_BUDGET.limit
    FRAME_BUDGET.limit = 0 if previous else limit  # no room: the writer decodes every frame again
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        s = convert(
            ConvertOptions("demos", [demos], out, encoding=enc, backend_options=backend, progress=False)
        )
        return time.perf_counter() - t0, s.frames, time.process_time() - c0
    finally:
        FRAME_BUDGET.limit = limit


def demos_cli(demos: Path, out: Path, *extra: str) -> tuple[float, float]:
    """`gfvla convert demos` as a user runs it, with `extra` options: (wall s, CPU s)."""
    cmd = [
        str(Path(sys.executable).with_name("gfvla")),
        "convert",
        "demos",
        str(demos),
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]
    return timed_command(cmd)


def _depth_bytes(root: Path) -> int:
    return sum(
        f.stat().st_size for f in (root / "videos").rglob("*.mp4") if "depth" in str(f.relative_to(root))
    )


def demos(tmp: Path, args) -> bool:
    src = args.demos or record_demos(tmp / "demos", args.demo_task, args.demo_episodes)
    rows: dict[str, list[float]] = {
        "cli": [],
        "cli_cpu": [],
        "gop10": [],
        "gop10_cpu": [],
        "now": [],
        "previous": [],
        "cpu": [],
    }
    frames = 0
    sizes = {}
    for r in range(args.repeats):
        t_cli, cpu_cli = demos_cli(src, tmp / f"dcli{r}")
        print(f"repeat {r}: gfvla convert demos {t_cli:.1f} s ({uptime()})", flush=True)
        t_gop, cpu_gop = demos_cli(src, tmp / f"dgop{r}", "--depth-gop", "10")
        print(f"repeat {r}: gfvla convert demos --depth-gop 10 {t_gop:.1f} s ({uptime()})", flush=True)
        rows["cli_cpu"].append(cpu_cli)
        rows["gop10"].append(t_gop)
        rows["gop10_cpu"].append(cpu_gop)
        t_now, frames, cpu_now = convert_demos(src, tmp / f"dnow{r}", previous=False)
        rows["cpu"].append(cpu_now)
        print(f"repeat {r}: in-process now {t_now:.1f} s, {frames} frames ({uptime()})", flush=True)
        t_prev, n_prev, _ = convert_demos(src, tmp / f"dprev{r}", previous=True)
        assert n_prev == frames, (n_prev, frames)
        sizes = {
            "ultrafast": _depth_bytes(tmp / f"dnow{r}"),
            "medium": _depth_bytes(tmp / f"dprev{r}"),
            "gop10": _depth_bytes(tmp / f"dgop{r}"),
        }
        for k, v in zip(("cli", "now", "previous"), (t_cli, t_now, t_prev)):
            rows[k].append(v)
        print(
            f"repeat {r}: gfvla convert demos {t_cli:.1f} s; in-process now {t_now:.1f} s, previous "
            f"{t_prev:.1f} s ({uptime()})",
            flush=True,
        )
        for p in tmp.glob(f"d*{r}"):
            shutil.rmtree(p, ignore_errors=True)
    m = {k: statistics.median(v) for k, v in rows.items()}
    print(f"\n(c) demos: {frames} frames, two RGB-D cameras; medians of {args.repeats}")
    print(
        f"gfvla convert demos (command) : {m['cli']:6.1f} s  {frames / m['cli']:6.1f} frames/s (target >= 30)"
    )
    print(
        f"  its CPU {m['cli_cpu']:.1f} s; with --depth-gop 10 (not the default: slower random reads in "
        "training) "
        f"{m['gop10']:.1f} s, {frames / m['gop10']:.1f} frames/s, CPU {m['gop10_cpu']:.1f} s, depth videos "
        f"{sizes['gop10'] / 1e6:.1f} MB"
    )
    print(
        f"in process, today's settings  : {m['now']:6.1f} s  {frames / m['now']:6.1f} frames/s; CPU "
        f"{1000 * m['cpu'] / frames:.1f} ms/frame over all threads, so at most "
        f"{os.cpu_count() * frames / m['cpu']:.1f} frames/s on {os.cpu_count()} idle cores however well it "
        "overlaps"
    )
    print(
        f"in process, previous settings : {m['previous']:6.1f} s  {frames / m['previous']:6.1f} frames/s   "
        f"speed-up {m['previous'] / m['now']:.2f}x"
    )
    print(
        f"depth videos: {sizes['ultrafast'] / 1e6:.1f} MB at x265 ultrafast, {sizes['medium'] / 1e6:.1f} MB "
        "at "
        f"medium ({sizes['ultrafast'] / max(1, sizes['medium']):.2f}x), both lossless",
        flush=True,
    )
    record(
        f"(c) `gfvla convert demos`, {frames} frames, two RGB-D cameras at 640x480, ArUco, as a command",
        f"{frames / m['cli']:.1f} frames/s ({m['cli']:.1f} s)",
        ">= 30 frames/s",
        frames / m["cli"] >= 30,
    )
    return frames / m["cli"] >= 30


def scaling(tmp: Path, args) -> bool:
    """`gfvla convert` as a user runs it (fresh interpreters: every converting process pays LeRobot's import),
    1 worker against 2, on each workload of `--scale-bags`; the target is checked on the largest. The fixed
    cost F of a run (interpreter, imports, planning, final checks, exit) follows from a 1-bag run and the
    largest, since t1(n) = F + n*w: it bounds the speed-up at (F + W) / (F + W/2) however well the work itself
    splits."""
    sizes = sorted(int(x) for x in str(args.scale_bags).split(","))
    med: dict[int, dict[str, float]] = {}
    frames: dict[int, int] = {}
    one = make_bags(
        tmp / "sbags1", 1, args.seconds
    )  # the fixed-cost probe: a 1-bag run is almost all fixed cost
    t_one = []
    for r in range(args.repeats):
        t_one.append(gfvla_cli(one, tmp / f"one_{r}", 1)[0])
        shutil.rmtree(tmp / f"one_{r}", ignore_errors=True)
    print(f"1 bag, 1 worker: {', '.join(f'{x:.1f} s' for x in t_one)}", flush=True)
    for n in sizes:
        bags = make_bags(tmp / f"sbags{n}", n, args.seconds)
        t: dict[str, list[float]] = {"cli1": [], "cli2": [], "cpu1": [], "cpu2": []}
        for r in range(args.repeats):
            load0 = uptime()
            c1, cpu1 = gfvla_cli(bags, tmp / f"c1_{n}_{r}", 1)
            c2, cpu2 = gfvla_cli(bags, tmp / f"c2_{n}_{r}", 2)
            t["cpu1"].append(cpu1)
            t["cpu2"].append(cpu2)
            e1, e2 = (json.loads((tmp / f"c{w}_{n}_{r}.report.json").read_text()) for w in (1, 2))
            assert e1["episodes"] == e2["episodes"] == n and e1["frames"] == e2["frames"], (e1, e2)
            frames[n] = e1["frames"]
            t["cli1"].append(c1)
            t["cli2"].append(c2)
            print(
                f"{n} bags, repeat {r}: x1 {c1:.1f} s, x2 {c2:.1f} s ({c1 / c2:.2f}x)  (before: {load0}; "
                "after: "
                f"{uptime()})",
                flush=True,
            )
            for p in list(tmp.glob(f"c?_{n}_{r}*")):
                shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink()
        med[n] = {k: statistics.median(v) for k, v in t.items()}
    print(
        f"\n(b) `gfvla convert trials --workers 1|2 --encoder-threads 1`, bags of {args.seconds:g} s; "
        "medians of "
        f"{args.repeats}"
    )
    print(f"{'bags':>5} {'frames':>7} {'1 worker':>10} {'2 workers':>10} {'speed-up':>9}")
    for n in sizes:
        m = med[n]
        print(f"{n:5d} {frames[n]:7d} {m['cli1']:8.1f} s {m['cli2']:8.1f} s {m['cli1'] / m['cli2']:8.2f}x")
    hi, t1 = sizes[-1], statistics.median(t_one)
    w = (med[hi]["cli1"] - t1) / (hi - 1)  # seconds of work per bag, from the 1-bag and the largest runs
    fixed = t1 - w
    print(
        f"fixed cost per run F = {fixed:.1f} s (the 1-bag run minus one bag of work), work {w:.2f} s per "
        "bag; "
        "the bound (F + W) / (F + W/2): "
        + ", ".join(f"{n} bags {(fixed + n * w) / (fixed + n * w / 2):.2f}x" for n in sizes)
    )
    print(
        "what 2 workers add beyond F + W/2 (child start, waiting for the slower rank, aggregate_datasets): "
        + ", ".join(f"{n} bags {med[n]['cli2'] - fixed - n * w / 2:.1f} s" for n in sizes)
    )
    cores = os.cpu_count() or 1
    print(
        f"CPU on {hi} bags: 1 worker {med[hi]['cpu1']:.1f} s (it keeps "
        f"{med[hi]['cpu1'] / med[hi]['cli1']:.2f} of "
        f"the {cores} cores busy), 2 workers {med[hi]['cpu2']:.1f} s; so on {cores} idle cores 2 workers can "
        "be at "
        f"most {med[hi]['cli1'] / (med[hi]['cpu2'] / cores):.2f}x faster with their CPU, "
        f"{med[hi]['cli1'] / (med[hi]['cpu1'] / cores):.2f}x if they needed no more CPU than 1 worker"
    )
    speedup = med[hi]["cli1"] / med[hi]["cli2"]
    print(f"speed-up on {hi} bags: {speedup:.2f}x (target >= 1.7x)", flush=True)
    record(
        f"(b) `--workers 2` against `--workers 1`, {hi} bags x {args.seconds:g} s",
        f"{speedup:.2f}x",
        ">= 1.7x (2 idle cores)",
        speedup >= 1.7,
    )
    return speedup >= 1.7


def old_tree(commit: str, dest: Path) -> tuple[Path, Path] | None:
    """`commit`'s tree exported into `dest/tree`, and a folder whose symlinks name its packages as they are
    imported (`gfvla_data`, `gfvla_conversion` -> conversion/gfvla_conversion/, or conversion/ in a tree from
    before it had rooms) for PYTHONPATH; None when git or the commit is missing."""
    if shutil.which("git") is None:
        return None
    try:
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", commit], check=True, capture_output=True
        ).stdout
    except subprocess.CalledProcessError:
        return None
    tree = dest / "tree"
    tree.mkdir(parents=True)
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    path = dest / "path"
    path.mkdir()
    (path / "gfvla_data").symlink_to(tree / "gfvla_data")
    nested = tree / "conversion" / "gfvla_conversion"
    (path / "gfvla_conversion").symlink_to(nested if nested.is_dir() else tree / "conversion")
    return tree, path


def timed_command(cmd: list[str], cwd: Path | None = None, env: dict | None = None) -> tuple[float, float]:
    """(wall s, CPU s: user+sys of the command and its children) of one command run to the end."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def trials_ab(tmp: Path, args) -> bool:
    """`gfvla convert trials` today against the same command of `--baseline-commit`, fresh interpreters, back
    to back; the target is old wall / new wall >= 2."""
    old = old_tree(args.baseline_commit, tmp / "old")
    if old is None:
        print(
            f"(d) skipped: no git, or no commit {args.baseline_commit} in {ROOT} (a checkout with history "
            "runs it)"
        )
        return True
    tree, path = old
    bags = make_bags(tmp / "abbags", args.trials_bags, args.seconds)
    py = sys.executable
    env_old = {**os.environ, "PYTHONPATH": str(path)}
    t: dict[str, list[tuple[float, float]]] = {"old": [], "new": []}
    frames = None
    for r in range(args.repeats):
        load0 = uptime()
        t["old"].append(
            timed_command(
                [
                    py,
                    "-c",
                    "import sys; from gfvla_data.cli import main; sys.exit(main())",
                    "convert",
                    "trials",
                    str(bags),
                    "--out",
                    str(tmp / f"ab_old{r}"),
                    "--map",
                    str(tree / "recipes" / "gfvla_sim_trials.yaml"),
                    "--no-progress",
                ],
                cwd=tree,
                env=env_old,
            )
        )
        t["new"].append(
            timed_command(
                [
                    str(Path(py).with_name("gfvla")),
                    "convert",
                    "trials",
                    str(bags),
                    "--out",
                    str(tmp / f"ab_new{r}"),
                    "--map",
                    str(TOPIC_MAP),
                    "--no-progress",
                ]
            )
        )
        reports = [json.loads((tmp / f"ab_{v}{r}.report.json").read_text()) for v in ("old", "new")]
        assert reports[0]["frames"] == reports[1]["frames"], reports
        frames = reports[1]["frames"]
        (ow, oc), (nw, nc) = t["old"][-1], t["new"][-1]
        print(
            f"trials repeat {r}: {args.baseline_commit} {ow:.1f} s wall / {oc:.1f} s CPU, today {nw:.1f} s / "
            f"{nc:.1f} s ({ow / nw:.2f}x wall)  (before: {load0}; after: {uptime()})",
            flush=True,
        )
        for p in list(tmp.glob(f"ab_*{r}*")):
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink()
    m = {v: (statistics.median(w for w, _ in x), statistics.median(c for _, c in x)) for v, x in t.items()}
    ratio = m["old"][0] / m["new"][0]
    print(
        f"\n(d) `gfvla convert trials`, {args.trials_bags} bags x {args.seconds:g} s, {frames} frames, 2 "
        "cameras "
        f"240x320, default options, fresh interpreters; medians of {args.repeats}"
    )
    print(f"{args.baseline_commit:>12}: {m['old'][0]:6.1f} s wall  {m['old'][1]:6.1f} s CPU")
    print(f"{'today':>12}: {m['new'][0]:6.1f} s wall  {m['new'][1]:6.1f} s CPU")
    print(
        f"speed-up {ratio:.2f}x wall (target >= 2x), CPU today / old {m['new'][1] / m['old'][1]:.2f}",
        flush=True,
    )
    record(
        f"(d) `gfvla convert trials` against the code of {args.baseline_commit}, {args.trials_bags} bags x "
        f"{args.seconds:g} s",
        f"{ratio:.2f}x wall",
        ">= 2x",
        ratio >= 2.0,
    )
    return ratio >= 2.0


def encoding_modes(tmp: Path, args) -> None:
    """(e) streaming against batch encoding of the same trial bags, in this process, back to back."""
    from gfvla_conversion.run.convert import ConvertOptions, convert
    from gfvla_conversion.write.encoding import EncodingOptions

    bags = make_bags(tmp / "encbags", args.trials_bags, args.seconds)
    t: dict[str, list[tuple[float, float]]] = {"streaming": [], "batch": []}
    frames = 0
    for r in range(args.repeats):
        for mode in t:
            t0, c0 = time.perf_counter(), time.process_time()
            s = convert(
                ConvertOptions(
                    "trials",
                    [bags],
                    tmp / f"enc_{mode}{r}",
                    topic_map=TOPIC_MAP,
                    encoder_threads=1,
                    progress=False,
                    encoding=EncodingOptions(streaming=mode == "streaming"),
                )
            )
            t[mode].append((time.perf_counter() - t0, time.process_time() - c0))
            frames = s.frames
            shutil.rmtree(tmp / f"enc_{mode}{r}", ignore_errors=True)
        print(
            f"encoding repeat {r}: streaming {t['streaming'][-1][0]:.1f} s, batch {t['batch'][-1][0]:.1f} s "
            f"({uptime()})",
            flush=True,
        )
    m = {k: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v)) for k, v in t.items()}
    print(
        f"\n(e) trials, {args.trials_bags} bags x {args.seconds:g} s, {frames} frames, in this process; "
        "medians of "
        f"{args.repeats}"
    )
    for k, (w, c) in m.items():
        print(f"{k:>10}: {w:6.1f} s wall  {c:6.1f} s CPU")
    print(
        f"streaming / batch: {m['streaming'][0] / m['batch'][0]:.2f} wall, "
        f"{m['streaming'][1] / m['batch'][1]:.2f} "
        f"CPU",
        flush=True,
    )


def _spec_of(dataset: Path):
    """The DatasetSpec convert used (from the roster in the first episode's provenance, cameras from info)."""
    import pyarrow.parquet as pq

    from gfvla_conversion.common import schema as S

    f = next((dataset / "data").rglob("*.parquet"))
    prov = json.loads(pq.read_table(f, columns=[S.GF_PROVENANCE]).column(0)[0].as_py())
    info = json.loads((dataset / "meta" / "info.json").read_text())
    cams = tuple(
        S.CameraSpec(k.rsplit(".", 1)[1], v["shape"][0], v["shape"][1])
        for k, v in info["features"].items()
        if v["dtype"] == "video"
    )
    return S.DatasetSpec(
        roster=S.Roster.from_dict(prov["roster"]),
        fps=info["fps"],
        cameras=cams,
        robot_type=info["robot_type"],
        vcodec="h264",
    )


if __name__ == "__main__":
    sys.exit(main())
