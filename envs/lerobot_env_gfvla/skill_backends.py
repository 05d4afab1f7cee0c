"""Skill back-ends: where the motion of a plan node's side comes from when its behaviour tree runs.

A back-end gives each `SkillNode` a generator that sets the arms' next 5 Hz commands in `ArmCommands` and
yields once per env step; it ends when the side's motion is done (the tree's verify node then checks the
world) or raises `SkillFailed` with the reason (the tree's retry / fail logic applies). Two exist:

* `ScriptedSkills` (default): the expert's pick and place primitives (`skills.py`), privileged block poses.
* `PolicySkills`: a LeRobot policy checkpoint (GF-VLA or any other) drives the robot. Observations come from the
  env as `gfvla sim eval-policy` builds them (the env follows the policy's training dataset where given), go
  through LeRobot's env and policy processors and `select_action`, and the 14-D action commands both arms: the
  policy is a whole-robot controller, the tree only decides when a node is done. A side ends as soon as its own
  verify condition holds, and fails when it does not within `node_steps` env steps. The policy also chooses the
  arm: a pick that the other gripper makes counts for the node, whose place then waits on that arm.

A third back-end implements the `SkillBackend` protocol.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from gfvla_data.errors import GfvlaError
from lerobot_env_gfvla.scene import ARMS
from lerobot_env_gfvla.skills import pick, place

if TYPE_CHECKING:
    from lerobot_env_gfvla.behavior import Execution, NodeOutcome
    from lerobot_env_gfvla.env import GfvlaBlocksEnv

SKILL_BACKENDS = ("scripted", "policy")
DEFAULT_NODE_STEPS = (
    60  # env steps (12 s at 5 Hz) a policy gets per node side; a scripted pick or place takes 20-35
)
Condition = Callable[[], "tuple[bool, str]"]  # the side's verify condition now: (holds, why / why not)
Skill = Iterator[None]


class SkillFailed(Exception):
    """A back-end gave up on a node side; the message is the node's failure reason."""


class SkillBackend(Protocol):
    name: str
    home_first: bool  # move both arms to the carrying-height home before the tree starts
    retreat_after: (
        bool  # open and lift both grippers once the tree succeeds (skills that end at their verify)
    )

    def make_env(self, task: str) -> GfvlaBlocksEnv:
        """The env this back-end's observations need."""

    def begin(self, env: GfvlaBlocksEnv, obs: dict) -> None:
        """A new run starts in `env`; `obs` is its observation after reset (and homing)."""

    def observe(self, obs: dict) -> None:
        """The env's observation after every env step."""

    def skill(self, ex: Execution, outcome: NodeOutcome, condition: Condition) -> Skill:
        """The generator of one node side (its arm is `outcome.arm`)."""

    def describe(self) -> dict:
        """What the result's JSON line says about the back-end."""


class ScriptedSkills:
    """The expert's Cartesian pick and place primitives."""

    name = "scripted"
    home_first = True
    retreat_after = False  # the place primitive retreats itself

    def make_env(self, task: str) -> GfvlaBlocksEnv:
        from lerobot_env_gfvla.env import GfvlaBlocksEnv

        return GfvlaBlocksEnv(task, obs_type="agent_pos")

    def begin(self, env: GfvlaBlocksEnv, obs: dict) -> None:
        pass

    def observe(self, obs: dict) -> None:
        pass

    def skill(self, ex: Execution, outcome: NodeOutcome, condition: Condition) -> Skill:
        placed = tuple(ex.placed)
        if outcome.node == "PickObjDual":
            return pick(
                ex.world, ex.cmds, outcome.arm, outcome.object, ex.goal(outcome.object), placed, ex.dt
            )
        return place(
            ex.world, ex.cmds, outcome.arm, outcome.object, lambda: ex.goal(outcome.object), placed, ex.dt
        )

    def describe(self) -> dict:
        return {"backend": self.name}


@dataclass
class PolicyDriver:
    """A LeRobot policy with its processors: one env observation -> one 14-D action, the steps of LeRobot's
    `rollout` for a single env."""

    policy: Any  # PreTrainedPolicy (anything with reset() and select_action(batch))
    preprocessor: Callable
    postprocessor: Callable
    env_preprocessor: Callable
    env_postprocessor: Callable
    task_description: str

    def reset(self) -> None:
        self.policy.reset()

    def action(self, obs: dict) -> np.ndarray:
        import torch
        from lerobot.envs.utils import preprocess_observation
        from lerobot.utils.constants import ACTION

        batch = preprocess_observation(obs)  # adds the batch dimension of one env
        batch["task"] = [self.task_description]
        batch = self.preprocessor(self.env_preprocessor(batch))
        with torch.inference_mode():
            act = self.policy.select_action(batch)
        act = self.env_postprocessor({ACTION: self.postprocessor(act)})[ACTION]
        out = act.to("cpu").numpy().reshape(-1)
        if out.shape != (14,):
            raise GfvlaError(
                f"the policy's action has {out.size} values; env gfvla_blocks takes 14 (per arm x y z "
                "roll pitch yaw gripper, left first)"
            )
        return out.astype(np.float64)


class PolicySkills:
    """A policy drives every node; each side ends when its verify condition holds or after `node_steps` steps."""

    name = "policy"
    home_first = False  # the policy starts where its training episodes started
    # a side ends the moment its verify condition holds, with the fingers still beside the block it let go of;
    # held there, they can touch it while the task's hold check runs
    retreat_after = True

    def __init__(
        self,
        driver: PolicyDriver,
        env_kwargs: dict,
        node_steps: int = DEFAULT_NODE_STEPS,
        label: str = "policy",
        info: dict | None = None,
    ):
        if node_steps < 1:
            raise GfvlaError(f"--node-steps {node_steps}: a policy needs at least 1 env step per node")
        self.driver, self.env_kwargs, self.node_steps, self.label = (
            driver,
            dict(env_kwargs),
            int(node_steps),
            label,
        )
        self.info = dict(info or {})
        self._obs: dict | None = None
        self._action: np.ndarray | None = None
        self.arm_changes = 0  # picks made by the other arm than the tree chose (the policy's choice stands)

    def make_env(self, task: str) -> GfvlaBlocksEnv:
        from lerobot_env_gfvla.env import GfvlaBlocksEnv

        return GfvlaBlocksEnv(**{**self.env_kwargs, "task": task})

    def begin(self, env: GfvlaBlocksEnv, obs: dict) -> None:
        self.driver.task_description = env.task_description  # the instruction rollout gives the policy
        self.driver.reset()
        self.arm_changes = 0  # counted per run
        self.observe(obs)

    def observe(self, obs: dict) -> None:
        self._obs, self._action = obs, None

    def _act(self) -> np.ndarray:
        if self._action is None:  # one policy call per env step, shared by the two sides of a dual node
            self._action = self.driver.action(self._obs)
        return self._action

    def skill(self, ex: Execution, outcome: NodeOutcome, condition: Condition) -> Skill:
        for _ in range(self.node_steps):
            self._follow_the_policys_arm(ex, outcome)
            if condition()[0]:
                return
            a = self._act()
            for i, arm in enumerate(ARMS):
                ex.cmds.cmd[arm] = a[7 * i : 7 * i + 7].copy()
            yield
        ok, why = condition()
        if not ok:
            raise SkillFailed(
                f"{self.label} did not reach the node's verify condition within {self.node_steps} env "
                f"steps ({self.node_steps * ex.dt:.0f} s): {why}"
            )

    def _follow_the_policys_arm(self, ex: Execution, outcome: NodeOutcome) -> None:
        """The policy chooses the arm itself (it learned the demonstrations' choice): a pick is done by whichever
        gripper holds the block, and that block's place by the same arm. Without this, every layout where the
        tree's arm choice differs from the policy's fails at a pick that the policy has made."""
        if outcome.node != "PickObjDual":
            return
        holder = ex.world.held_by(outcome.object)
        if holder and holder != outcome.arm:
            outcome.arm = holder
            ex.arm_of[outcome.object] = holder
            self.arm_changes += 1

    def describe(self) -> dict:
        return {
            "backend": self.name,
            **self.info,
            "node_steps": self.node_steps,
            "picks_by_the_other_arm": self.arm_changes,
        }


PROCESSOR_FILES = ("policy_preprocessor.json", "policy_postprocessor.json")


def _check_checkpoint(path: Path) -> None:
    if not path.is_dir():
        raise GfvlaError(
            f"--policy-path {path}: not a folder; pass a checkpoint's pretrained_model folder, e.g. "
            "outputs/RUN/checkpoints/last/pretrained_model"
        )
    missing = [f for f in ("config.json", "model.safetensors", *PROCESSOR_FILES) if not (path / f).is_file()]
    if missing:
        raise GfvlaError(
            f"--policy-path {path}: not a LeRobot policy checkpoint (no {missing[0]}); pass a "
            "checkpoint's pretrained_model folder, e.g. outputs/RUN/checkpoints/last/pretrained_model"
        )


def load_policy_skills(
    policy_path: Path,
    task: str,
    dataset_root: Path | None = None,
    device: str = "cpu",
    node_steps: int = DEFAULT_NODE_STEPS,
) -> PolicySkills:
    """The policy back-end of a checkpoint, loaded as `gfvla sim eval-policy` loads it (LeRobot's plugin
    registration, `make_policy`, `make_pre_post_processors`, `make_env_pre_post_processors`)."""
    policy_path = Path(policy_path)
    _check_checkpoint(policy_path)
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.factory import make_env_pre_post_processors
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.utils.import_utils import register_third_party_plugins

    from lerobot_env_gfvla.configuration import GfvlaBlocksEnvConfig
    from lerobot_env_gfvla.evaluate_policy import check_policy_inputs_match

    env_cfg = GfvlaBlocksEnvConfig(task=task, dataset_root=str(dataset_root) if dataset_root else None)
    register_third_party_plugins()
    try:
        policy_cfg = PreTrainedConfig.from_pretrained(str(policy_path))
    except Exception as exc:  # draccus / json errors of a config.json that is not a policy's
        raise GfvlaError(
            f"--policy-path {policy_path}: config.json is not a LeRobot policy config "
            f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
        ) from None
    policy_cfg.pretrained_path = str(policy_path)
    policy_cfg.device = device
    check_policy_inputs_match(policy_cfg, env_cfg)
    action = policy_cfg.output_features.get("action")
    if action is None or tuple(action.shape) != (14,):
        raise GfvlaError(
            f"--policy-path {policy_path}: the policy's action has shape "
            f"{None if action is None else tuple(action.shape)}; env gfvla_blocks takes 14 values (per "
            "arm x y z roll pitch yaw gripper, left first)"
        )
    policy = make_policy(cfg=policy_cfg, env_cfg=env_cfg)
    policy.eval()
    pre, post = make_pre_post_processors(
        policy_cfg=policy_cfg,
        pretrained_path=str(policy_path),
        preprocessor_overrides={"device_processor": {"device": str(policy.config.device)}},
    )
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    kwargs = {k: v for k, v in env_cfg.gym_kwargs.items() if k != "max_episode_steps"}
    driver = PolicyDriver(policy, pre, post, env_pre, env_post, task_description="")
    skills = PolicySkills(
        driver,
        kwargs,
        node_steps,
        label=f"policy {policy_cfg.type}",
        info={
            "policy": str(policy_path),
            "policy_type": policy_cfg.type,
            "dataset_root": str(dataset_root) if dataset_root else None,
        },
    )
    return skills
