"""Gymnasium env of the block world for LeRobot: 14-D absolute Cartesian actions at 5 Hz, interpolated to physics.

Observation (dict): `pixels` = {camera: HxWx3 uint8} (top camera by default), `agent_pos` = 14-D measured
state (per arm x, y, z, roll, pitch, yaw of the TCP, gripper openness 1 = open; left arm first) and, with
`obs_type="pixels_agent_pos_env_state"`, `environment_state` = per block x, y, z, roll, pitch, yaw (task
order, or the training dataset's object order given as `env_state_objects`; a block of that list the task
lacks reads zeros) and, with `scene_graph` = {"hands", "objects", "max_entities", "engine"} (the training
dataset's roster and engine settings), `scene_graph` = the causal GraphEncoding vector of `scene_graph_obs`
(-> observation.scene_graph). The TCP frame is the gripper's: z points from the fingertips up to the wrist, so
a gripper pointing straight down has roll = pitch = 0; yaw turns the closing direction (its y axis).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from gfvla_data.errors import GfvlaError
from lerobot_env_gfvla.geometry import quat_from_rpy
from lerobot_env_gfvla.scene import ARMS
from lerobot_env_gfvla.sim import BlockWorld
from lerobot_env_gfvla.success import SuccessTracker, goal_reached
from lerobot_env_gfvla.tasks import make_layout, parse_task

CONTROL_HZ = 5
ACTION_LOW = np.array([-0.6, -0.5, 0.0, -np.pi, -np.pi / 2, -np.pi, 0.0] * 2, dtype=np.float32)
ACTION_HIGH = np.array([0.6, 0.5, 0.5, np.pi, np.pi / 2, np.pi, 1.0] * 2, dtype=np.float32)
STATE_NAMES = [f"{a}_{k}" for a in ARMS for k in ("x", "y", "z", "roll", "pitch", "yaw", "gripper")]
TRACK_EVERY = 10  # physics steps between success/event updates (20 ms)


def _slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - s) * th) * q0 + np.sin(s * th) * q1) / np.sin(th)


class GfvlaBlocksEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        task: str = "letter_L",
        obs_type: str = "pixels_agent_pos",
        cameras: tuple[str, ...] = ("top",),
        observation_width: int = 320,
        observation_height: int = 240,
        render_mode: str = "rgb_array",
        visualization_width: int = 320,
        visualization_height: int = 240,
        shadowsize: int = 256,
        env_state_objects: tuple[str, ...] | None = None,
        scene_graph: dict | None = None,
    ):
        parse_task(task)  # fail early, one line, on a bad name
        self.task = task
        self.obs_type = obs_type
        self.cameras = tuple(cameras)
        self.width, self.height = int(observation_width), int(observation_height)
        self.viz_size = (int(visualization_width), int(visualization_height))
        self.render_mode = render_mode
        self.layout = make_layout(task, 0)
        self.task_description = self.layout.task.instruction
        self.world = BlockWorld(self.layout, "grippers", shadowsize=shadowsize)
        self.control_dt = 1.0 / CONTROL_HZ
        self.substeps = int(round(self.control_dt / self.world.dt))
        self._renderer = None
        self._viz_renderer = None
        self.tracker: SuccessTracker | None = None
        self.steps = 0
        self.last_episode: dict | None = None
        # Watchers of the episodes (a live view: `live_graph.LiveGraphWatcher`; a trial's bag recorder:
        # `record_trials.PhysicsRecorder`): on_reset(env) after each reset, on_substep(env) after every physics
        # step, on_step(env, action, info) after every env step.
        self.watchers: list = []
        self.env_state_objects = (
            tuple(env_state_objects) if env_state_objects else tuple(self.world.block_ids)
        )
        extra = [b for b in self.world.block_ids if b not in self.env_state_objects]
        if extra:
            raise GfvlaError(
                f"environment_state: the task {task!r} has blocks {extra} that the training dataset's "
                f"objects {list(self.env_state_objects)} lack; evaluate on the dataset's task"
            )
        self.graph_observer = None
        if scene_graph is not None:
            from gfvla_data.config import EngineConfig
            from lerobot_env_gfvla.scene_graph_obs import GraphRoster, SceneGraphObserver

            roster = GraphRoster(
                tuple(scene_graph["hands"]), tuple(scene_graph["objects"]), int(scene_graph["max_entities"])
            )
            self.graph_observer = SceneGraphObserver(
                roster, EngineConfig.from_dict(scene_graph.get("engine") or {}), list(self.world.block_ids)
            )
        obs = {"agent_pos": spaces.Box(-np.inf, np.inf, (14,), np.float64)}
        if obs_type.startswith("pixels"):
            obs["pixels"] = spaces.Dict(
                {c: spaces.Box(0, 255, (self.height, self.width, 3), np.uint8) for c in self.cameras}
            )
        if obs_type.endswith("env_state"):
            obs["environment_state"] = spaces.Box(
                -np.inf, np.inf, (6 * len(self.env_state_objects),), np.float64
            )
        if self.graph_observer is not None:
            obs["scene_graph"] = spaces.Box(-np.inf, np.inf, (self.graph_observer.roster.size,), np.float32)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)

    # --------------------------------------------------------------------------------------------------------
    def _get_renderer(self, viz: bool = False):
        from lerobot_env_gfvla.rendering import SceneRenderer

        if viz and self.viz_size != (self.width, self.height):
            if self._viz_renderer is None:
                self._viz_renderer = SceneRenderer(self.world.model, *self.viz_size)
            return self._viz_renderer
        if self._renderer is None:
            self._renderer = SceneRenderer(self.world.model, self.width, self.height)
        return self._renderer

    def agent_pos(self) -> np.ndarray:
        w = self.world
        out = []
        for a in ARMS:
            p = w.tcp_pose(a)
            out += [*p.pos, *p.rpy, w.gripper_openness(a)]
        return np.asarray(out, dtype=np.float64)

    def environment_state(self) -> np.ndarray:
        w = self.world
        present = set(w.block_ids)
        return np.concatenate(
            [
                np.r_[w.block_pose(b).pos, w.block_pose(b).rpy] if b in present else np.zeros(6)
                for b in self.env_state_objects
            ]
        )

    def _obs(self) -> dict:
        obs = {"agent_pos": self.agent_pos()}
        if "pixels" in self.observation_space.spaces:
            r = self._get_renderer()
            obs["pixels"] = {c: r.render(self.world.data, c)[0] for c in self.cameras}
        if "environment_state" in self.observation_space.spaces:
            obs["environment_state"] = self.environment_state()
        if self.graph_observer is not None:
            obs["scene_graph"] = self.graph_observer.encode()
        return obs

    def _info(self) -> dict:
        ev = [e.to_dict() for e in self.tracker.events]
        grasps = [e for e in ev if e["kind"] == "grasp"]
        places = [e for e in ev if e["kind"] == "place"]
        return {
            "is_success": bool(self.tracker.success),
            "events": ev,
            "n_grasps": len(grasps),
            "n_grasps_ok": sum(bool(e["success"]) for e in grasps),
            "n_places": len(places),
            "n_places_ok": sum(bool(e["success"]) for e in places),
            "seed": self.layout.seed,
        }

    def episode_summary(self) -> dict:
        """The current episode so far: success, steps, grasp/place events, goal-pose errors."""
        return {
            "seed": self.layout.seed,
            "success": bool(self.tracker.success),
            "steps": self.steps,
            "events": [e.to_dict() for e in self.tracker.events],
            "pose_error_6d": self.tracker.pose_errors(),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.tracker is not None and self.steps > 0:
            # Vector envs reset a finished episode within the step that ends it (gymnasium's same-step
            # autoreset); its summary stays readable here.
            self.last_episode = self.episode_summary()
        layout_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.layout = make_layout(self.task, layout_seed)
        self.world.reset_to(self.layout)
        self.world.step(50)  # let blocks settle onto the table
        self.tracker = SuccessTracker(self.world, self.layout, t0=self.world.time)
        if self.graph_observer is not None:
            self.graph_observer.reset(self.world)
        self._last_cmd = {
            a: (self.world.target_pose(a).pos.copy(), self.world.target_pose(a).quat.copy()) for a in ARMS
        }
        self.steps = 0
        for watcher in self.watchers:
            watcher.on_reset(self)
        return self._obs(), self._info()

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(14), ACTION_LOW, ACTION_HIGH)
        w = self.world
        goals = {}
        for i, arm in enumerate(ARMS):
            v = a[7 * i : 7 * i + 7]
            goals[arm] = (v[:3], quat_from_rpy(v[3:6]))
            w.set_gripper(arm, v[6])
        for k in range(1, self.substeps + 1):
            s = k / self.substeps
            for arm in ARMS:  # the 5 Hz command, interpolated to the physics rate
                (p0, q0), (p1, q1) = self._last_cmd[arm], goals[arm]
                w.set_target(arm, p0 + s * (p1 - p0), _slerp(q0, q1, s))
            w.step()
            if self.graph_observer is not None:
                self.graph_observer.sample(w)
            for watcher in self.watchers:
                watcher.on_substep(self)
            if k % TRACK_EVERY == 0:
                self.tracker.update()
        self._last_cmd = {arm: (goals[arm][0].copy(), goals[arm][1].copy()) for arm in ARMS}
        self.steps += 1
        _, res = goal_reached(w, self.layout)
        reward = float(np.mean([r.ok for r in res]))
        terminated = bool(self.tracker.success)
        info = self._info()
        for watcher in self.watchers:
            watcher.on_step(self, a, info)
        return self._obs(), reward, terminated, False, info

    def render(self):
        return self._get_renderer(viz=True).render(self.world.data, "top")[0]

    def close(self):
        for r in (self._renderer, self._viz_renderer):
            if r is not None:
                r.close()
        self._renderer = self._viz_renderer = None
