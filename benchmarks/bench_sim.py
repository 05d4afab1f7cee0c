"""Speed of the simulated block world on one core.

Prints
(1) the wall time to render and record a human demonstration at 640x480 (both cameras RGB-D: H.264 + 16-bit
    depth PNGs + ground truth), scaled to a 20 s demonstration; target <= 30 s;
(2) env steps/s with one camera (top, 320x240) under the scripted expert; target >= 20;
(3) for information: RGB render fps at 640x480 and a robot-trial MCAP recording's speed (x real time).
The process is pinned to one CPU and Mesa's llvmpipe to one thread. Medians over the repeats. Exits 1 if a
target is missed.

    .venv/bin/python benchmarks/bench_sim.py [--repeats 3] [--task letter_L]
"""

from __future__ import annotations

import os

from _report import record

os.environ["LP_NUM_THREADS"] = "1"  # llvmpipe rasteriser threads: one core means one
os.environ.setdefault("MUJOCO_GL", "egl")
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--task", default="letter_L")
    ap.add_argument(
        "--shadows", action="store_true", help="measure with shadows on (default off, as recorded)"
    )
    args = ap.parse_args()
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        print("note: could not pin to one CPU")

    from lerobot_env_gfvla.env import GfvlaBlocksEnv
    from lerobot_env_gfvla.expert import ScriptedExpert
    from lerobot_env_gfvla.record_demos import record_demo
    from lerobot_env_gfvla.record_trials import record_trial
    from lerobot_env_gfvla.rendering import SceneRenderer, backend
    from lerobot_env_gfvla.sim import BlockWorld
    from lerobot_env_gfvla.tasks import make_layout

    ok = True
    # (1) demonstration recording
    per20 = []
    for r in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "demo"
            out.mkdir()
            t = time.perf_counter()
            st = record_demo(args.task, r, out, 640, 480, 30, depth=True, shadows=args.shadows)
            wall = time.perf_counter() - t
        per20.append(wall * 20.0 / st["duration_s"])
        print(
            f"demo {args.task} seed {r}: {st['duration_s']:.1f} s of video ({st['frames']} frames x 2 "
            "cameras) "
            f"recorded in {wall:.1f} s (render {st['render_s']:.1f} s) -> {per20[-1]:.1f} s per 20 s demo"
        )
    med = statistics.median(per20)
    hit = med <= 30.0
    ok &= hit
    print(
        f"[{'ok' if hit else 'MISSED'}] demo recording: median {med:.1f} s per 20 s demonstration at 640x480 "
        f"(target <= 30 s), backend {backend()}"
    )
    record("record a 20 s demo at 640x480, two RGB-D cameras, one core", f"{med:.1f} s", "<= 30 s", hit)

    # (2) env steps/s with one camera
    env = GfvlaBlocksEnv(args.task, cameras=("top",), observation_width=320, observation_height=240)
    rates = []
    for r in range(args.repeats):
        env.reset(seed=r)
        ex = ScriptedExpert(env)
        ex.reset()
        n = 60
        t = time.perf_counter()
        for _ in range(n):
            env.step(ex.act())
        rates.append(n / (time.perf_counter() - t))
    env.close()
    med = statistics.median(rates)
    hit = med >= 20.0
    ok &= hit
    print(
        f"[{'ok' if hit else 'MISSED'}] env step with one 320x240 camera: median {med:.1f} steps/s (target "
        ">= 20; "
        f"each step = 0.2 s of physics = 100 steps + success tracking + one render)"
    )
    record("env steps with one 320x240 camera, one core", f"{med:.1f} steps/s", ">= 20", hit)

    # (3) information only
    w = BlockWorld(make_layout(args.task, 0), "hands")
    rd = SceneRenderer(w.model, 640, 480)
    for depth in (False, True):
        fps = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            for _ in range(30):
                rd.render(w.data, "top", depth=depth)
            fps.append(30 / (time.perf_counter() - t))
        print(f"render 640x480 top {'RGB-D' if depth else 'RGB'}: median {statistics.median(fps):.0f} fps")
    rd.close()
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        res = record_trial("shape_cube", 0, Path(tmp) / "t.mcap", 640, 480)
        wall = time.perf_counter() - t
        size = (Path(tmp) / "t.mcap").stat().st_size / 1e6
    print(
        f"trial MCAP shape_cube (2 cameras 640x480 JPEG @30 Hz, poses @100 Hz): {res['duration_s']:.1f} s in "
        f"{wall:.1f} s ({res['duration_s'] / wall:.2f}x real time), {size:.1f} MB"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
