"""`gfvla sim record-trials`: dual-arm robot trials as ROS 2 MCAP files (docs/raw_formats.md, "Dual-arm robot trial").

Each stream gets its own clock: a start offset of tens of ms and per-message jitter, applied to the header
stamps (sensor time), so a converter must align the streams; log_time is the stamp plus a small transport delay.
The jitter is Gaussian, as on real robots, so a stamp now and then lies a millisecond or two behind the one
logged before it (in a few of every hundred long trials); `gfvla convert trials` puts such messages back in
stamp order within its `--stamp-tolerance` (docs/raw_formats.md).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np
from mcap_ros2.writer import Writer
from tqdm import tqdm

from gfvla_data.errors import GfvlaError
from lerobot_env_gfvla import __version__
from lerobot_env_gfvla.env import GfvlaBlocksEnv
from lerobot_env_gfvla.expert import ScriptedExpert
from lerobot_env_gfvla.geometry import quat_from_rpy
from lerobot_env_gfvla.rendering import SceneRenderer
from lerobot_env_gfvla.ros2_msgs import MSGDEFS, header, pose_stamped, static_transform
from lerobot_env_gfvla.scene import ARMS
from lerobot_env_gfvla.tasks import make_layout
from lerobot_env_gfvla.writers import atomic_dir

CAMERA_HZ = 30
STATE_HZ = 100
EPOCH_NS = 1_767_225_600 * 1_000_000_000  # 2026-01-01T00:00:00Z: trials carry plausible ROS times
TAIL_S = 0.5  # keep recording this long after success


@dataclass
class StreamClock:
    """A sensor's clock relative to the simulator: constant offset plus Gaussian jitter per message."""

    offset_s: float
    jitter_s: float
    delay_s: float
    rng: np.random.Generator

    def stamp(self, t: float) -> tuple[int, int]:
        s = t + self.offset_s + self.rng.normal(0.0, self.jitter_s)
        stamp = EPOCH_NS + int(round(max(s, 0.0) * 1e9))
        return stamp, stamp + int(round((self.delay_s + abs(self.rng.normal(0, 0.001))) * 1e9))


class PhysicsRecorder:
    """An env watcher (`GfvlaBlocksEnv.watchers`) that records after every physics step."""

    def __init__(self, record: Callable[[], None]):
        self.record = record

    def on_reset(self, env) -> None:
        pass

    def on_substep(self, env) -> None:
        self.record()

    def on_step(self, env, action, info) -> None:
        pass


def record_trial(
    task: str,
    seed: int,
    path: Path,
    width: int = 640,
    height: int = 480,
    jpeg_quality: int = 90,
    shadows: bool = False,
) -> dict:
    env = GfvlaBlocksEnv(task, obs_type="agent_pos")
    env.reset(seed=seed)
    expert = ScriptedExpert(env)
    expert.reset()
    w = env.world
    renderer = SceneRenderer(w.model, width, height, shadows=shadows)
    rng = np.random.default_rng([seed, 2])
    clocks: dict[str, StreamClock] = {}

    def clock(name: str, jitter: float) -> StreamClock:
        if name not in clocks:
            clocks[name] = StreamClock(rng.uniform(0.005, 0.045), jitter, rng.uniform(0.001, 0.01), rng)
        return clocks[name]

    f = open(path, "wb")
    writer = Writer(f)
    schemas = {k: writer.register_msgdef(k, v) for k, v in MSGDEFS.items()}
    seq: dict[str, int] = {}

    def put(topic: str, kind: str, msg: dict, log_ns: int) -> None:
        seq[topic] = seq.get(topic, 0) + 1
        writer.write_message(
            topic, schemas[kind], msg, log_time=log_ns, publish_time=log_ns, sequence=seq[topic]
        )

    t0 = w.time
    counters = {"physics": 0, "frame": 0, "info": 0}
    state_every = int(round(1.0 / STATE_HZ / w.dt))
    stamp0, log0 = clock("/instruction", 0.0).stamp(0.0)
    put("/instruction", "std_msgs/msg/String", {"data": env.task_description}, log0)
    # Camera extrinsics as ROS publishes them: each camera's optical frame (x right, y down, z forward) in the
    # world frame of the poses, once on /tf_static (CameraInfo carries none).
    put(
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        {
            "transforms": [
                static_transform(stamp0, "world", f"camera_{cam.name}", cam.T_world_camera())
                for cam in env.layout.cameras
            ]
        },
        log0,
    )

    def camera_info(t: float) -> None:
        for cam in env.layout.cameras:
            k = cam.intrinsics(width, height)
            st, lt = clock(f"/camera/{cam.name}/camera_info", 0.002).stamp(t)
            kmat = [k["fx"], 0.0, k["cx"], 0.0, k["fy"], k["cy"], 0.0, 0.0, 1.0]
            put(
                f"/camera/{cam.name}/camera_info",
                "sensor_msgs/msg/CameraInfo",
                {
                    "header": header(st, f"camera_{cam.name}"),
                    "height": height,
                    "width": width,
                    "distortion_model": "plumb_bob",
                    "d": k["distortion"],
                    "k": kmat,
                    "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
                    "p": [k["fx"], 0.0, k["cx"], 0.0, 0.0, k["fy"], k["cy"], 0.0, 0.0, 0.0, 1.0, 0.0],
                    "binning_x": 0,
                    "binning_y": 0,
                    "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
                },
                lt,
            )

    def on_physics() -> None:
        t = w.time - t0
        counters["physics"] += 1
        if counters["physics"] % state_every == 0:
            for a in ARMS:
                p = w.tcp_pose(a)
                st, lt = clock(f"/{a}_arm/ee_pose", 0.0015).stamp(t)
                put(f"/{a}_arm/ee_pose", "geometry_msgs/msg/PoseStamped", pose_stamped(st, p.pos, p.quat), lt)
            st, lt = clock("/grippers/joint_states", 0.0015).stamp(t)
            put(
                "/grippers/joint_states",
                "sensor_msgs/msg/JointState",
                {
                    "header": header(st, "grippers"),
                    "name": ["left_gripper", "right_gripper"],
                    "position": [w.gripper_openness(a) for a in ARMS],
                    "velocity": [],
                    "effort": [],
                },
                lt,
            )
        while t >= counters["frame"] / CAMERA_HZ - 1e-9:
            tf = counters["frame"] / CAMERA_HZ
            for cam in env.layout.cameras:
                rgb, _ = renderer.render(w.data, cam.name)
                ok, jpg = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
                st, lt = clock(f"/camera/{cam.name}/image_raw/compressed", 0.003).stamp(tf)
                put(
                    f"/camera/{cam.name}/image_raw/compressed",
                    "sensor_msgs/msg/CompressedImage",
                    {"header": header(st, f"camera_{cam.name}"), "format": "jpeg", "data": jpg.tobytes()},
                    lt,
                )
            for b in w.block_ids:
                bp = w.block_pose(b)
                st, lt = clock(f"/objects/{b}/pose", 0.002).stamp(tf)
                put(
                    f"/objects/{b}/pose",
                    "geometry_msgs/msg/PoseStamped",
                    pose_stamped(st, bp.pos, bp.quat),
                    lt,
                )
            if counters["frame"] % CAMERA_HZ == 0:
                camera_info(tf)
            counters["frame"] += 1

    env.watchers.append(PhysicsRecorder(on_physics))
    success_at = None
    info: dict = {}
    try:
        on_physics()
        for _ in range(env.layout.max_steps):
            action = expert.act()
            t = w.time - t0
            for i, a in enumerate(ARMS):
                v = action[7 * i : 7 * i + 7]
                st, lt = clock(f"/{a}_arm/target_pose", 0.001).stamp(t)
                put(
                    f"/{a}_arm/target_pose",
                    "geometry_msgs/msg/PoseStamped",
                    pose_stamped(st, v[:3], quat_from_rpy(v[3:6])),
                    lt,
                )
            st, lt = clock("/grippers/command", 0.001).stamp(t)
            put(
                "/grippers/command",
                "sensor_msgs/msg/JointState",
                {
                    "header": header(st, "grippers"),
                    "name": ["left_gripper", "right_gripper"],
                    "position": [float(action[6]), float(action[13])],
                    "velocity": [],
                    "effort": [],
                },
                lt,
            )
            _, _, terminated, _, info = env.step(action)
            if terminated and success_at is None:
                success_at = w.time
            if success_at is not None and w.time - success_at >= TAIL_S:
                break
        result = {
            "task": env.layout.name,
            "seed": seed,
            "success": bool(info.get("is_success")),
            "events": info.get("events", []),
            "pose_error_6d": env.tracker.pose_errors(),
            "duration_s": w.time - t0,
        }
        writer.add_metadata(
            "gfvla_trial",
            {
                "task": env.layout.name,
                "seed": str(seed),
                "success": "true" if result["success"] else "false",
                "events": json.dumps(result["events"]),
                "pose_error_6d": json.dumps(result["pose_error_6d"]),
                "instruction": env.task_description,
                "cameras": json.dumps([c.name for c in env.layout.cameras]),
                "clock_offsets_s": json.dumps({k: round(c.offset_s, 6) for k, c in clocks.items()}),
                "source": f"gfvla sim record-trials (lerobot_env_gfvla {__version__}, mujoco "
                f"{mujoco.__version__})",
            },
        )
    finally:
        writer.finish()
        f.close()
        renderer.close()
        env.close()
    return result


def record_trials(
    task: str,
    episodes: int,
    out: Path,
    seed: int = 0,
    width: int = 640,
    height: int = 480,
    progress: bool = True,
    shadows: bool = False,
) -> list[dict]:
    make_layout(task, seed)
    if episodes < 1:
        raise GfvlaError(f"--episodes {episodes}: need at least 1 episode")
    results = []
    with atomic_dir(Path(out)) as tmp:
        for i in tqdm(range(episodes), desc=f"trials {task}", disable=not progress):
            results.append(
                record_trial(task, seed + i, tmp / f"trial_{i:06d}.mcap", width, height, shadows=shadows)
            )
    return results
