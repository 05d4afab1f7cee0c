"""LeRobot environment config `gfvla_blocks`: `lerobot-eval --env.type=gfvla_blocks --env.task=TASK ...`."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_env_gfvla.env import CONTROL_HZ

GYM_ID = "lerobot_env_gfvla/GfvlaBlocks-v0"


@EnvConfig.register_subclass("gfvla_blocks")
@dataclass
class GfvlaBlocksEnvConfig(EnvConfig):
    """The simulated dual-arm block world.

    Observations: `pixels/<cam>` (HxWx3 uint8; `cameras`, default top only) -> observation.images.<cam>,
    `agent_pos` (14-D) -> observation.state and, with obs_type `pixels_agent_pos_env_state`, block poses ->
    observation.environment_state. Action: 14-D absolute Cartesian targets (per arm x y z roll pitch yaw gripper,
    left first, gripper 1 = open) at 5 Hz. `task` is a task name from `gfvla sim tasks` (with +variations).
    `episode_length` (env steps) defaults to the task's own step limit.
    """

    task: str | None = "letter_L"
    fps: int = CONTROL_HZ
    episode_length: int | None = None
    obs_type: str = "pixels_agent_pos"
    cameras: list[str] = field(default_factory=lambda: ["top"])
    observation_height: int = 240
    observation_width: int = 320
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(default_factory=lambda: {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(14,)),
    })
    features_map: dict[str, str] = field(default_factory=lambda: {
        ACTION: ACTION, "agent_pos": OBS_STATE, "environment_state": OBS_ENV_STATE,
    })

    def __post_init__(self):
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(14,))
        if self.obs_type.startswith("pixels"):
            for cam in self.cameras:
                self.features[f"pixels/{cam}"] = PolicyFeature(
                    type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3))
                self.features_map[f"pixels/{cam}"] = f"{OBS_IMAGES}.{cam}"
        if self.obs_type.endswith("env_state"):
            from lerobot_env_gfvla.tasks import make_layout

            n = len(make_layout(self.task, 0).placements)
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(6 * n,))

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
        return {"task": self.task, "obs_type": self.obs_type, "cameras": tuple(self.cameras),
                "observation_width": self.observation_width, "observation_height": self.observation_height,
                "render_mode": self.render_mode, "max_episode_steps": steps}
