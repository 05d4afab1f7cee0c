"""LeRobot environment config `gfvla_blocks`: `lerobot-eval --env.type=gfvla_blocks --env.task=TASK ...`."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_env_gfvla.env import CONTROL_HZ

OBS_SCENE_GRAPH = "observation.scene_graph"

GYM_ID = "lerobot_env_gfvla/GfvlaBlocks-v0"


@EnvConfig.register_subclass("gfvla_blocks")
@dataclass
class GfvlaBlocksEnvConfig(EnvConfig):
    """The simulated dual-arm block world.

    Observations: `pixels/<cam>` (HxWx3 uint8; `cameras`, default top only) -> observation.images.<cam>,
    `agent_pos` (14-D) -> observation.state and, with obs_type `pixels_agent_pos_env_state`, block poses ->
    observation.environment_state. Action: 14-D absolute Cartesian targets (per arm x y z roll pitch yaw
    gripper, left first, gripper 1 = open) at 5 Hz. `task` is a task name from `gfvla sim tasks` (with
    +variations). `episode_length` (env steps) defaults to the task's own step limit.

    `dataset_root` = the root of the dataset a policy was trained on: the observations then follow it (cameras
    and their size, `observation.environment_state` in its object order, `observation.scene_graph` with its
    roster and engine settings, computed causally in the env), whatever `obs_type`, `cameras` and the sizes
    say. A dataset feature the env cannot provide is a one-line error. `scene_graph=true` without a dataset
    gives the graph over the task's own grippers and blocks.
    """

    task: str | None = "letter_L"
    fps: int = CONTROL_HZ
    episode_length: int | None = None
    obs_type: str = "pixels_agent_pos"
    cameras: list[str] = field(default_factory=lambda: ["top"])
    observation_height: int = 240
    observation_width: int = 320
    render_mode: str = "rgb_array"
    dataset_root: str | None = None
    scene_graph: bool = False
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(14,)),
        }
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "environment_state": OBS_ENV_STATE,
        }
    )

    def __post_init__(self):
        from lerobot_env_gfvla.tasks import make_layout

        layout = make_layout(self.task, 0)
        self._env_state_objects = None
        self._scene_graph = None
        if self.dataset_root:
            self._follow_dataset(layout)
        elif self.scene_graph:
            from lerobot_env_gfvla.scene_graph_obs import GraphRoster

            roster = GraphRoster.of_grippers_and([p.block.id for p in layout.placements])
            self._scene_graph = {
                "hands": list(roster.hands),
                "objects": list(roster.objects),
                "max_entities": roster.max_entities,
                "engine": {},
            }
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(14,))
        if self.obs_type.startswith("pixels"):
            for cam in self.cameras:
                # Keyed by the policy-side name: lerobot-eval --eval.recording=true writes these keys as
                # dataset features, which cannot hold a '/'.
                key = f"{OBS_IMAGES}.{cam}"
                self.features[key] = PolicyFeature(
                    type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3)
                )
                self.features_map[key] = key
        if self.obs_type.endswith("env_state"):
            n = len(self._env_state_objects or layout.placements)
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(6 * n,))
        if self._scene_graph is not None:
            n = self._scene_graph["max_entities"]
            self.features["scene_graph"] = PolicyFeature(type=FeatureType.STATE, shape=(8 * n + 4 * n * n,))
            self.features_map["scene_graph"] = OBS_SCENE_GRAPH

    def _follow_dataset(self, layout) -> None:
        from gfvla_data.errors import GfvlaError
        from lerobot_env_gfvla.dataset_obs import read_dataset_observation

        obs = read_dataset_observation(self.dataset_root)
        env_side = (
            f"env gfvla_blocks (task {self.task}) observes cameras {[c.name for c in layout.cameras]}, "
            "agent_pos, environment_state, scene_graph"
        )
        if obs.unknown:
            raise GfvlaError(
                f"dataset {obs.root}: feature {obs.unknown[0]} has no counterpart in the env: "
                f"{env_side}; train without it or extend the env"
            )
        missing = [c for c in obs.cameras if c not in {cam.name for cam in layout.cameras}]
        if missing:
            raise GfvlaError(
                f"dataset {obs.root}: camera {OBS_IMAGES}.{missing[0]} has no counterpart in the env: "
                f"{env_side}"
            )
        sizes = set(obs.cameras.values())
        if len(sizes) > 1:
            raise GfvlaError(
                f"dataset {obs.root}: cameras have different sizes {obs.cameras}; env gfvla_blocks "
                "renders every camera at one size: convert with one image size"
            )
        blocks = [p.block.id for p in layout.placements]
        roster = (obs.scene_graph or {}).get("objects") or obs.env_state_objects
        if roster is not None and [b for b in blocks if b not in roster]:
            extra = [b for b in blocks if b not in roster]
            raise GfvlaError(
                f"dataset {obs.root}: its objects {list(roster)} lack the env's blocks {extra} (task "
                f"{self.task}); evaluate on the task the dataset was recorded on"
            )
        if obs.fps != CONTROL_HZ:
            logging.getLogger(__name__).warning(
                "dataset %s is at %d fps but gfvla_blocks steps at %d Hz: a policy that plays one dataset "
                "frame per "
                "env step runs %.3gx too slow; convert with 'gfvla convert trials ... --fps %d', or give the "
                "policy "
                "a stride of %g frames per step",
                obs.root,
                obs.fps,
                CONTROL_HZ,
                CONTROL_HZ,
                obs.fps / CONTROL_HZ,
                CONTROL_HZ,
                obs.fps / CONTROL_HZ,
            )
        self.cameras = list(obs.cameras)
        if obs.cameras:
            self.observation_height, self.observation_width = next(iter(sizes))
        self.obs_type = (
            ("pixels_" if obs.cameras else "") + "agent_pos" + ("_env_state" if obs.env_state_objects else "")
        )
        self._env_state_objects = obs.env_state_objects
        self._scene_graph = obs.scene_graph

    @property
    def package_name(self) -> str:
        return "lerobot_env_gfvla"

    @property
    def gym_id(self) -> str:
        return GYM_ID  # one id for all tasks; the task travels in gym_kwargs

    @property
    def gym_kwargs(self) -> dict:
        from lerobot_env_gfvla.tasks import make_layout

        steps = self.episode_length or make_layout(self.task, 0).max_steps
        return {
            "task": self.task,
            "obs_type": self.obs_type,
            "cameras": tuple(self.cameras),
            "observation_width": self.observation_width,
            "observation_height": self.observation_height,
            "render_mode": self.render_mode,
            "max_episode_steps": steps,
            "env_state_objects": self._env_state_objects,
            "scene_graph": self._scene_graph,
        }
