"""`GfvlaConfig`: the GF-VLA policy's configuration, registered with LeRobot as `--policy.type=gfvla`."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.optim import AdamWConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from lerobot_policy_gfvla.errors import GfvlaPolicyError
from lerobot_policy_gfvla.graph_tokens import SCENE_GRAPH_KEY, entities_from_encoding_size
from lerobot_policy_gfvla.scheduler_gfvla import HoldThenAnnealSchedulerConfig

HEAD_SCHEDULES = ("alternate", "joint")
PLAN_FIELDS = ("compact", "core", "full")
ACTION_FRAMES = ("world", "object")
ACTION_PLANS = ("bytes", "steps")


@PreTrainedConfig.register_subclass("gfvla")
@dataclass
class GfvlaConfig(PreTrainedConfig):
    """GF-VLA (arXiv 2508.05342): scene-graph, image, state and instruction tokens into one LLaMA-family
    transformer with two LoRA adapters, `plan` (generates the behaviour-tree plan as JSON text) and `action`
    (predicts a chunk of 14-D dual-arm actions, conditioned on the plan).

    Inputs: `observation.state` (required), `observation.scene_graph` (the gfvla graph encoding, length 8N + 4N^2;
    required unless `use_graph=false`; never normalized), `observation.images.*` (optional, any number of cameras),
    `observation.environment_state` (optional), the task string. Output: `action`.

    Training targets: `action` chunks, and with `use_cot` the episode's plan (`gf.plan`, gfvla.plan/1 JSON) read
    once from the training dataset's parquet files.

    Parameters a user is likely to change:
        backbone: a pretrained LLaMA-family model (hub name or local folder) loaded with `from_pretrained`; None
            (default) builds a small random LlamaConfig in code from `hidden_size` ... `intermediate_size`.
        train_backbone: train the backbone's own weights besides the LoRA adapters (default: yes for an in-code
            backbone, whose random weights must learn; no for a pretrained one).
        use_graph / use_cot / dual_head: the paper's ablations (no graph tokens; no plan, the action head sees the
            instruction only; one shared adapter for both heads).
        head_schedule: `alternate` (one head per training step: the plan head on every `plan_every`-th step, the
            action head on the others) or `joint` (both every step).
        plan_every: with `alternate`, the plan head's share of the steps (4, the default: one in four; 2: every
            other step). The plan head converges within a few thousand steps, the action head needs many more.
        control_fps / action_stride: the env's control rate and how many dataset frames make one env step; a
            dataset must have fps == control_fps * action_stride (30 fps data: action_stride=6).
        chunk_size / n_action_steps: actions predicted per call and executed before the next call (env steps).
        plan_fields: `compact` (default: the plan's decisions, node, hand, object and poses, in the compact text of
            `compact_plan.py`, about 55 bytes for one block), `core` (the same decisions as JSON, `reason` and
            `verify` left empty, about 280 bytes) or `full` (the dataset's plan JSON as written, about 880 bytes).
        action_plan: how the action head reads the plan (with `use_cot`): `bytes` (default: the plan text, one
            position per byte, about 250 for three blocks) or `steps` (one token per node from the parsed plan:
            node, and per hand object, target, pose and relative placement; see plan_steps.py). The plan head
            writes text either way; with `steps` a three-block plan is 6 positions of the action head's sequence
            instead of about 250 (on tower_square, 1.55 times the training steps in the same wall time).
        input_std_floor: the smallest scale the normalizer divides `observation.state` and
            `observation.environment_state` by (their std, or half their min-max range, is raised to it; see
            gfvla_dataset/stats_guard.py). 0.01 is 1 cm / 10 mrad, ten times the physical resolution of gfvla
            datasets (SI units), so a component that is constant in the dataset cannot explode at evaluation;
            0 keeps LeRobot's statistics as they are.
        action_frame: `world` (default: the action head predicts each arm's absolute target) or `object` (it
            predicts, per arm and step, which frame the target is in, one of the environment state's objects or
            the world, and the target in that frame; see action_frames.py). `object` needs
            `observation.environment_state` and a dataset converted by gfvla (its subtasks give the frames).
        optimizer_lr / scheduler_warmup_steps / scheduler_anneal_fraction: the preset's peak learning rate
            (AdamW), its linear warm-up, and the last part of the run (of lerobot-train's --steps) over which it
            anneals to zero (cosine).
    """

    n_obs_steps: int = 1
    chunk_size: int = 10
    n_action_steps: int = 5
    control_fps: int = 5
    action_stride: int = 1

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    # Backbone.
    backbone: str | None = None
    train_backbone: bool | None = None
    # The in-code backbone's default size (0.5 M parameters with GF-VLA's own layers) trains to 98 % on
    # single_hand_move in under 20 minutes on one CPU core and acts within the 5 Hz loop (docs/policy.md).
    hidden_size: int = 128
    num_hidden_layers: int = 2
    num_attention_heads: int = 4
    intermediate_size: int = 344

    # LoRA adapters (one per head, or one shared with dual_head=false).
    lora_r: int = 8
    lora_alpha: int = 16
    lora_dropout: float = 0.0
    lora_target_modules: list[str] = field(default_factory=lambda: ["q_proj", "k_proj", "v_proj", "o_proj"])

    # Ablations and the head schedule.
    use_graph: bool = True
    use_cot: bool = True
    dual_head: bool = True
    head_schedule: str = "alternate"
    plan_every: int = 4

    # Images: resized to this size, then a small convolutional stem gives rows x cols tokens per camera.
    image_height: int = 96
    image_width: int = 128
    image_token_rows: int = 3
    image_token_cols: int = 4

    # Text lengths in bytes (the byte tokenizer: one token per UTF-8 byte).
    max_instruction_len: int = 128
    max_plan_len: int = 384
    plan_fields: str = "compact"
    action_plan: str = "bytes"
    # Filled from the training plans with action_plan=steps: the object names a node's one-hot is over.
    plan_objects: list[str] = field(default_factory=list)

    # What the action head's targets are relative to.
    action_frame: str = "world"

    # Normalization: a floor on the inputs' scale (0 = LeRobot's statistics unchanged).
    input_std_floor: float = 0.01

    # Filled from the dataset by validate_features (the scene graph is kept out of input_features so that no
    # normalizer ever sees it: most of its entries have zero variance).
    scene_graph_dim: int | None = None

    # Training preset. The learning rate is held after a linear warm-up, then anneals to zero over the last
    # `scheduler_anneal_fraction` of the run: at a constant rate the plan loss spikes from time to time once it is
    # small (0.004 to 0.2-0.36 and back within ~50 steps on one demo), and the weights saved after the last step can
    # land in such a spike.
    optimizer_lr: float = 3e-4
    optimizer_weight_decay: float = 0.01
    optimizer_grad_clip_norm: float = 1.0
    scheduler_warmup_steps: int = 0
    scheduler_anneal_fraction: float = 0.25

    def __post_init__(self):
        super().__post_init__()
        if self.n_obs_steps != 1:
            raise GfvlaPolicyError(
                f"--policy.n_obs_steps={self.n_obs_steps}: GF-VLA uses the current observation "
                "only; set it to 1"
            )
        if not 1 <= self.n_action_steps <= self.chunk_size:
            raise GfvlaPolicyError(
                f"--policy.n_action_steps={self.n_action_steps} must be between 1 and "
                f"--policy.chunk_size={self.chunk_size}"
            )
        if self.scheduler_warmup_steps < 0:
            raise GfvlaPolicyError(
                f"--policy.scheduler_warmup_steps={self.scheduler_warmup_steps}: must be 0 or more"
            )
        if not 0.0 < self.scheduler_anneal_fraction <= 1.0:
            raise GfvlaPolicyError(
                f"--policy.scheduler_anneal_fraction={self.scheduler_anneal_fraction}: must be in "
                "(0, 1], the part of the run over which the learning rate anneals to zero"
            )
        for name in (
            "control_fps",
            "action_stride",
            "hidden_size",
            "num_hidden_layers",
            "num_attention_heads",
            "intermediate_size",
            "lora_r",
            "max_instruction_len",
            "max_plan_len",
            "image_height",
            "image_width",
            "image_token_rows",
            "image_token_cols",
        ):
            if getattr(self, name) < 1:
                raise GfvlaPolicyError(f"--policy.{name}={getattr(self, name)}: must be a positive integer")
        if self.hidden_size % self.num_attention_heads:
            raise GfvlaPolicyError(
                f"--policy.hidden_size={self.hidden_size} is not divisible by "
                f"--policy.num_attention_heads={self.num_attention_heads}; pick sizes that divide"
            )
        if self.head_schedule not in HEAD_SCHEDULES:
            raise GfvlaPolicyError(
                f"--policy.head_schedule={self.head_schedule!r}: use one of {list(HEAD_SCHEDULES)}"
            )
        if self.plan_every < 2:
            raise GfvlaPolicyError(
                f"--policy.plan_every={self.plan_every}: must be 2 or more (the plan head on one "
                "step in plan_every); --policy.head_schedule=joint trains both every step"
            )
        if not self.input_std_floor >= 0:
            raise GfvlaPolicyError(
                f"--policy.input_std_floor={self.input_std_floor}: must be 0 (off) or positive"
            )
        if self.action_frame not in ACTION_FRAMES:
            raise GfvlaPolicyError(
                f"--policy.action_frame={self.action_frame!r}: use one of {list(ACTION_FRAMES)}"
            )
        if self.action_plan not in ACTION_PLANS:
            raise GfvlaPolicyError(
                f"--policy.action_plan={self.action_plan!r}: use one of {list(ACTION_PLANS)}"
            )
        if self.plan_fields not in PLAN_FIELDS:
            raise GfvlaPolicyError(
                f"--policy.plan_fields={self.plan_fields!r}: use one of {list(PLAN_FIELDS)}"
            )

    @property
    def trains_backbone(self) -> bool:
        return self.backbone is None if self.train_backbone is None else self.train_backbone

    @property
    def image_tokens_per_camera(self) -> int:
        return self.image_token_rows * self.image_token_cols

    @property
    def graph_num_entities(self) -> int:
        return 0 if not self.scene_graph_dim else entities_from_encoding_size(self.scene_graph_dim)

    def validate_features(self) -> None:
        if OBS_STATE not in self.input_features:
            raise GfvlaPolicyError(
                f"GF-VLA needs {OBS_STATE} among the inputs; the dataset or env provides "
                f"{sorted(self.input_features)}"
            )
        if self.input_features[OBS_STATE].shape[0] < 1:
            raise GfvlaPolicyError(f"{OBS_STATE} has shape {self.input_features[OBS_STATE].shape}")
        if ACTION not in self.output_features:
            raise GfvlaPolicyError(f"GF-VLA predicts {ACTION}; the dataset has no {ACTION} feature")
        graph = self.input_features.pop(SCENE_GRAPH_KEY, None)
        if graph is not None:
            self.scene_graph_dim = int(graph.shape[0])
            entities_from_encoding_size(self.scene_graph_dim)  # refuses a length that is not 8N + 4N^2
        if self.use_graph and not self.scene_graph_dim:
            raise GfvlaPolicyError(
                f"--policy.use_graph=true needs {SCENE_GRAPH_KEY} (a dataset converted by gfvla "
                "has it); convert with gfvla or pass --policy.use_graph=false"
            )
        if self.action_frame == "object":
            env = self.env_state_dim()
            if not env or env % 6:
                raise GfvlaPolicyError(
                    "--policy.action_frame=object needs observation.environment_state (6 numbers per object: "
                    "x y z roll pitch yaw); train on a gfvla dataset with it, or use --policy.action_frame=world"
                )
            dims = (self.input_features[OBS_STATE].shape[0], self.output_features[ACTION].shape[0])
            if dims != (14, 14):
                raise GfvlaPolicyError(
                    f"--policy.action_frame=object needs the dual-arm 14-D state and action (7 per arm); "
                    f"the dataset has {dims[0]} and {dims[1]}; use --policy.action_frame=world"
                )
        for key, ft in self.image_features.items():
            if len(ft.shape) != 3 or ft.shape[0] != 3:
                raise GfvlaPolicyError(
                    f"{key}: expected a 3-channel image (C, H, W), got shape {tuple(ft.shape)}"
                )

    def env_state_dim(self) -> int:
        ft: PolicyFeature | None = self.input_features.get(OBS_ENV_STATE)
        return 0 if ft is None or ft.type is not FeatureType.ENV else int(ft.shape[0])

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> HoldThenAnnealSchedulerConfig:
        return HoldThenAnnealSchedulerConfig(
            num_warmup_steps=self.scheduler_warmup_steps, anneal_fraction=self.scheduler_anneal_fraction
        )

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> list[int]:
        # In dataset frames: one env step is action_stride frames of a dataset at control_fps * action_stride.
        return list(range(0, self.chunk_size * self.action_stride, self.action_stride))

    @property
    def reward_delta_indices(self) -> None:
        return None
