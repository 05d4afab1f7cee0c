"""GF-VLA acting in the block world, trained by LeRobot's own `lerobot-train` on a real converted dataset (one expert
trial of single_hand_move, converted the documented way, no cameras):

- a tiny GF-VLA with its plan head (use_cot, the default schedule) trained on that one episode moves the block on
  that episode's seed, with the plan it generated itself from the first observation; the same with the action
  head's targets relative to the block (`--policy.action_frame=object`);
- the input guard: the dataset's roll and pitch are constant up to simulator noise (std ~1e-4 rad), and a 1 mrad tilt
  or a 1 mm shift of the block moves the trained policy's normalized inputs by at most 0.1 and its actions by less
  than a millimetre, where LeRobot's raw statistics turn the same tilt into several standard deviations.

No success rate is asserted: one seed, the one it was trained on, either succeeds or does not.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_policy_lerobot import ROOT, built_once, exe, record_and_convert, run

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]
TASK = "single_hand_move"
SEED = 0  # the one trial's seed: record_and_convert records from seed 0
ACT_FLAGS = [
    "--policy.type=gfvla",
    "--policy.hidden_size=64",
    "--policy.num_hidden_layers=2",
    "--policy.num_attention_heads=2",
    "--policy.intermediate_size=128",
    "--policy.optimizer_lr=1e-3",
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
]
STEPS = 600


@pytest.fixture(scope="module")
def one_episode(tmp_path_factory, worker_id) -> Path:
    def build(base: Path) -> None:
        # The windowed causal graphs (in the dataset and, following it, in the env): with the online engine's
        # graphs this one-episode model grasps and places the block on its seed but not within the task's
        # tolerance; what the online graphs do to a trained policy is not yet measured (docs/policy.md).
        engine = ROOT / "recipes" / "engine_causal_window.yaml"
        record_and_convert(base, 1, "gfvla_sim_trials_no_cameras.yaml", "--config", engine)

    return built_once(tmp_path_factory, worker_id, "gfvla_one_episode", build) / "data"


def _train_on(one_episode: Path, tmp_path_factory, worker_id, name: str, extra: list[str]) -> Path:
    def build(folder: Path) -> None:
        run(
            [
                exe("lerobot-train"),
                f"--dataset.repo_id=local/{TASK}",
                f"--dataset.root={one_episode}",
                *ACT_FLAGS,
                *extra,
                f"--steps={STEPS}",
                "--batch_size=8",
                "--num_workers=0",
                f"--save_freq={STEPS}",
                "--log_freq=100",
                "--env_eval_freq=0",
                "--seed=0",
                f"--output_dir={folder / 'run'}",
            ],
            timeout=800,
        )

    folder = built_once(tmp_path_factory, worker_id, name, build)
    return folder / "run" / "checkpoints" / "last" / "pretrained_model"


@pytest.fixture(scope="module")
def acting(one_episode, tmp_path_factory, worker_id) -> Path:
    """The checkpoint of a tiny GF-VLA trained on the one episode (about a minute on one core)."""
    return _train_on(one_episode, tmp_path_factory, worker_id, "gfvla_one_episode_trained", [])


@pytest.fixture(scope="module")
def acting_in_object_frames(one_episode, tmp_path_factory, worker_id) -> Path:
    """The same with the action head's targets relative to the block its step names."""
    extra = ["--policy.action_frame=object"]
    return _train_on(one_episode, tmp_path_factory, worker_id, "gfvla_one_episode_object_frames", extra)


def _eval_on_its_seed(policy_path: Path, dataset: Path) -> dict:
    from lerobot_env_gfvla.evaluate_policy import PolicyEvalOptions, eval_policy

    return eval_policy(
        PolicyEvalOptions(
            policy_path=policy_path, task=TASK, episodes=1, seed=SEED, dataset_root=dataset, progress=False
        )
    )


def test_a_gfvla_trained_on_one_episode_moves_the_block_on_its_seed(one_episode, acting):
    result = _eval_on_its_seed(acting, one_episode)
    run0 = result["runs"][0]
    assert run0["success"], run0
    assert result["grasps"] >= 1 and result["places"] >= 1


def test_a_gfvla_with_object_relative_targets_moves_the_block_on_its_seed(
    one_episode, acting_in_object_frames
):
    result = _eval_on_its_seed(acting_in_object_frames, one_episode)
    run0 = result["runs"][0]
    assert run0["success"], run0
    assert result["grasps"] >= 1 and result["places"] >= 1


def _env_observation(dataset: Path):
    """The first raw observation of the env following the dataset on the dataset's seed, with its task string."""
    from lerobot.envs.factory import make_env

    from lerobot_env_gfvla.configuration import GfvlaBlocksEnvConfig

    cfg = GfvlaBlocksEnvConfig(task=TASK, dataset_root=str(dataset))
    vec = next(iter(next(iter(make_env(cfg, n_envs=1, use_async_envs=False).values())).values()))
    try:
        obs, _ = vec.reset(seed=[SEED])
        task = list(vec.call("task_description"))
    finally:
        vec.close()
    return obs, task, cfg


def _actions_and_inputs(policy, pre, post, env_pre, obs, task) -> tuple[torch.Tensor, dict]:
    """What lerobot-eval's rollout does with one observation: the chunk of actions (env units) and the normalized
    inputs the policy saw."""
    from lerobot.envs.utils import preprocess_observation

    batch = preprocess_observation(obs)
    batch["task"] = task
    batch = pre(env_pre(batch))
    policy.reset()
    with torch.no_grad():
        chunk = policy.predict_action_chunk(batch)
    inputs = {
        k: v.clone() for k, v in batch.items() if k in ("observation.state", "observation.environment_state")
    }
    return post(chunk[0]), inputs


def test_the_input_guard_keeps_a_1mm_1mrad_change_of_a_constant_input_small(one_episode, acting):
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.factory import make_env_pre_post_processors
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.utils.import_utils import register_third_party_plugins

    from lerobot_policy_gfvla.processor_gfvla import make_gfvla_pre_post_processors

    stats = json.loads((one_episode / "meta" / "stats.json").read_text())
    state_std = np.asarray(stats["observation.state"]["std"])
    roll = 3  # per arm: x y z roll pitch yaw gripper; the left arm's roll
    assert state_std[roll] < 1e-3, state_std  # the dataset property the guard is for

    register_third_party_plugins()
    cfg = PreTrainedConfig.from_pretrained(str(acting))
    cfg.pretrained_path = str(acting)
    obs, task, env_cfg = _env_observation(one_episode)
    policy = make_policy(cfg=cfg, env_cfg=env_cfg).eval()
    pre, post = make_pre_post_processors(policy_cfg=cfg, pretrained_path=str(acting))
    env_pre, _ = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=cfg)
    # the same weights with LeRobot's raw dataset statistics, as without the guard
    raw_cfg = PreTrainedConfig.from_pretrained(str(acting))
    raw_cfg.input_std_floor = 0.0
    raw_stats = {
        k: {s: torch.as_tensor(np.asarray(v, dtype=np.float32)) for s, v in d.items()}
        for k, d in stats.items()
        if k in ("observation.state", "observation.environment_state", "action")
    }
    raw_pre, raw_post = make_gfvla_pre_post_processors(raw_cfg, raw_stats)

    def moved(column: str, index: int, by: float) -> dict:
        out = dict(obs)
        out[column] = np.array(obs[column], copy=True)
        out[column][:, index] += by
        return out

    tilted = moved("agent_pos", roll, 1e-3)  # the left gripper rolled by 1 mrad
    shifted = moved("environment_state", 0, 1e-3)  # the block 1 mm along x
    a0, x0 = _actions_and_inputs(policy, pre, post, env_pre, obs, task)
    positions = [0, 1, 2, 7, 8, 9]  # x y z of each arm's commanded pose
    for changed, follows in ((tilted, 1e-3), (shifted, 2e-3)):
        a1, x1 = _actions_and_inputs(policy, pre, post, env_pre, changed, task)
        shift = max(float((x1[k] - x0[k]).abs().max()) for k in x0)
        assert shift <= 0.1 + 1e-4  # 1 mm or 1 mrad over the 1e-2 floor
        # a tilt the dataset never varied leaves the commanded positions alone; a shifted block is followed by
        # about as much as it moved, not more
        assert float((a1 - a0)[..., positions].abs().max()) < follows

    _, r0 = _actions_and_inputs(policy, raw_pre, raw_post, env_pre, obs, task)
    _, r1 = _actions_and_inputs(policy, raw_pre, raw_post, env_pre, tilted, task)
    assert float((r1["observation.state"] - r0["observation.state"]).abs().max()) > 3.0  # raw: several sigma


def _gfvla(*args: str):
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "gfvla_cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )


def test_validate_names_the_near_constant_inputs_and_guard_stats_writes_a_view_without_them(
    one_episode, tmp_path
):
    """What a user of ACT or diffusion does: validate warns, guard-stats writes a view, LeRobot reads the view."""
    import hashlib

    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    before = hashlib.sha256((one_episode / "meta" / "stats.json").read_bytes()).hexdigest()
    r = _gfvla("validate", one_episode)
    assert r.returncode == 0, r.stderr
    warned = [line for line in (r.stdout + r.stderr).splitlines() if "have a std below" in line]
    assert any("observation.state: " in w and "left_roll" in w and "right_pitch" in w for w in warned), warned
    assert any("observation.environment_state: " in w and "red_cube.roll" in w for w in warned), warned

    view = tmp_path / "view"
    r = _gfvla("guard-stats", one_episode, "--out", view)
    assert r.returncode == 0, r.stderr
    assert (
        hashlib.sha256((one_episode / "meta" / "stats.json").read_bytes()).hexdigest() == before
    )  # DATA kept
    assert (view / "data").is_symlink() and not (tmp_path / "view.partial").exists()
    r = _gfvla("validate", view)
    assert r.returncode == 0 and "have a std below" not in r.stdout + r.stderr, r.stdout + r.stderr
    meta = LeRobotDatasetMetadata(f"local/{TASK}", root=view)
    assert float(np.min(np.asarray(meta.stats["observation.state"]["std"]))) >= 1e-2
    raw = json.loads((one_episode / "meta" / "stats.json").read_text())
    np.testing.assert_array_equal(
        meta.stats["action"]["std"], np.asarray(raw["action"]["std"])
    )  # outputs kept
    again = _gfvla("guard-stats", one_episode, "--out", view)
    assert again.returncode != 0 and len(again.stderr.strip().splitlines()) == 1 and "exists" in again.stderr
