"""`gfvla sim record-demos`: human demonstration folders (docs/raw_formats.md, "Human demonstration folder")."""

from __future__ import annotations

import time
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from gfvla_data.errors import GfvlaError
from gfvla_data.scene_graph import write_graphs_jsonl
from gfvla_data.tracks import Entity, make_tracks, write_tracks
from gfvla_dataset.video_writer import H264Writer
from lerobot_env_gfvla import __version__
from lerobot_env_gfvla.demonstrator import Demonstrator
from lerobot_env_gfvla.groundtruth import FrameLog, hands_json, relations, scene_graphs
from lerobot_env_gfvla.plan import plan_json
from lerobot_env_gfvla.rendering import SceneRenderer
from lerobot_env_gfvla.sim import BlockWorld
from lerobot_env_gfvla.tasks import make_layout
from lerobot_env_gfvla.writers import (
    atomic_dir,
    calibration,
    write_depth_png,
    write_json,
    write_markers_yaml,
    write_objects_yaml,
)

MAX_DEMO_S = 240.0


def record_demo(
    task: str,
    seed: int,
    out: Path,
    width: int = 640,
    height: int = 480,
    fps: int = 30,
    depth: bool = True,
    shadowsize: int = 256,
    shadows: bool = False,
) -> dict:
    """Record one demonstration into the existing empty folder `out`; returns timing figures."""
    layout = make_layout(task, seed)
    world = BlockWorld(layout, "hands", shadowsize=shadowsize)
    world.step(50)  # settle the blocks before the clock starts
    t0 = world.time
    rng = np.random.default_rng([seed, 1])
    demo = Demonstrator(world, rng)
    renderer = SceneRenderer(world.model, width, height, shadows=shadows)
    cams = list(layout.cameras)
    writers, depth_dirs = {}, {}
    for cam in cams:
        d = out / "cameras" / cam.name
        d.mkdir(parents=True)
        writers[cam.name] = H264Writer(d / "rgb.mp4", width, height, fps)
        write_json(d / "calibration.json", calibration(cam, width, height))
        if depth and cam.depth:
            depth_dirs[cam.name] = d / "depth"
            depth_dirs[cam.name].mkdir()
    entities = [("left_hand", "hand", "hand"), ("right_hand", "hand", "hand")] + [
        (b, "object", world.block_shape[b]) for b in world.block_ids
    ]
    pos, rpy, times = [], [], []
    t_render = 0.0
    gen = demo.run()
    running = True
    k = 0
    while running:
        # Capture frame k once the physics clock reaches k / fps.
        while world.time - t0 >= k / fps - 1e-9:
            tr = time.perf_counter()
            for cam in cams:
                rgb, dep = renderer.render(world.data, cam.name, depth=cam.name in depth_dirs)
                writers[cam.name].write(rgb)
                if dep is not None:
                    write_depth_png(depth_dirs[cam.name] / f"{k:06d}.png", dep)
            t_render += time.perf_counter() - tr
            p, o = [], []
            for a in ("left", "right"):
                hp = world.hand_pose(a)
                p.append(hp.pos)
                o.append(hp.rpy)
            for b in world.block_ids:
                bp = world.block_pose(b)
                p.append(bp.pos)
                o.append(bp.rpy)
            pos.append(p)
            rpy.append(o)
            times.append(k / fps)
            k += 1
        try:
            next(gen)
        except StopIteration:
            running = False
        world.step()
        if world.time - t0 > MAX_DEMO_S:
            raise GfvlaError(
                f"task {task} seed {seed}: demonstration ran past {MAX_DEMO_S} s; this is a bug, report it"
            )
    for w in writers.values():
        w.close()
    renderer.close()
    contacts = {b: world.contacts(b) for b in world.block_ids}
    fl = FrameLog(np.asarray(times), entities, np.asarray(pos), np.asarray(rpy), contacts)
    edges, segments = relations(demo.log, fl)
    gt = out / "ground_truth"
    gt.mkdir()
    tracks = make_tracks(
        [Entity(*e) for e in entities],
        fl.position,
        fps,
        orientation=fl.orientation,
        source=str(gt / "tracks.parquet"),
    )
    write_tracks(tracks, gt / "tracks.parquet")
    write_graphs_jsonl(scene_graphs(fl, edges), gt / "graphs.jsonl")
    write_json(gt / "segments.json", {"schema": "gfvla.segments/1", "fps": fps, "subtasks": segments})
    write_json(gt / "plan.json", plan_json(layout, [sl.step for sl in demo.log.steps]))
    write_json(gt / "hands.json", hands_json(demo.log))
    write_markers_yaml(out / "markers.yaml", world.markers)
    write_objects_yaml(out / "objects.yaml", [p.block for p in layout.placements])
    (out / "instruction.txt").write_text(layout.task.instruction + "\n")
    write_json(
        out / "meta.json",
        {
            "format": "gfvla.demo/1",
            "fps": float(fps),
            "num_frames": k,
            "task": layout.name,
            "instruction": layout.task.instruction,
            "cameras": [c.name for c in cams],
            "seed": seed,
            "source": f"gfvla sim record-demos (lerobot_env_gfvla {__version__}, mujoco {mujoco.__version__})",
        },
    )
    return {"frames": k, "duration_s": k / fps, "render_s": t_render}


def record_demos(
    task: str,
    episodes: int,
    out: Path,
    seed: int = 0,
    width: int = 640,
    height: int = 480,
    fps: int = 30,
    depth: bool = True,
    progress: bool = True,
    shadows: bool = False,
) -> list[dict]:
    make_layout(task, seed)  # unknown task names fail here, before anything is written
    if episodes < 1:
        raise GfvlaError(f"--episodes {episodes}: need at least 1 episode")
    stats = []
    with atomic_dir(Path(out)) as tmp:
        for i in tqdm(range(episodes), desc=f"demos {task}", disable=not progress):
            d = tmp / f"demo_{i:06d}"
            d.mkdir()
            stats.append(record_demo(task, seed + i, d, width, height, fps, depth, shadows=shadows))
    return stats
