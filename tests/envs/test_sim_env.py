"""The LeRobot environment: gymnasium's checker, the observation/action contract, plugin discovery, and a
short `lerobot-eval` run with an untrained tiny ACT checkpoint built here."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import lerobot_env_gfvla  # noqa: F401  (registers the gym id)
from lerobot_env_gfvla.env import GfvlaBlocksEnv


def test_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env

    env = GfvlaBlocksEnv("shape_cube", observation_width=64, observation_height=48)
    check_env(env, skip_render_check=False)
    env.close()


def test_observation_action_contract_and_info():
    env = gym.make(
        "lerobot_env_gfvla/GfvlaBlocks-v0",
        task="relative_above",
        obs_type="pixels_agent_pos_env_state",
        cameras=("top", "oblique"),
        observation_width=64,
        observation_height=48,
        max_episode_steps=3,
    )
    obs, info = env.reset(seed=0)
    assert set(obs["pixels"]) == {"top", "oblique"} and obs["pixels"]["top"].shape == (48, 64, 3)
    assert obs["pixels"]["top"].dtype == np.uint8 and obs["pixels"]["top"].std() > 1
    assert obs["agent_pos"].shape == (14,) and obs["environment_state"].shape == (12,)
    assert obs["agent_pos"][6] == pytest.approx(1.0, abs=0.05) and obs["agent_pos"][13] == pytest.approx(
        1.0, abs=0.05
    )
    assert obs["agent_pos"][0] < 0 < obs["agent_pos"][7]  # left arm first
    u = env.unwrapped
    assert u.task == "relative_above" and "triangle block" in u.task_description
    assert env.action_space.shape == (14,) and u.metadata["render_fps"] == 5
    hold = obs["agent_pos"].astype(np.float32).copy()
    hold[2] += 0.05
    hold[6] = 0.0  # close the left gripper while lifting it 5 cm
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(hold)
    assert truncated and not terminated and info["is_success"] is False
    assert obs["agent_pos"][2] == pytest.approx(hold[2], abs=0.01) and obs["agent_pos"][6] < 0.2
    assert {"events", "n_grasps", "n_places"} <= set(info)
    frame = env.render()
    assert frame.ndim == 3 and frame.dtype == np.uint8
    env.close()


def test_lerobot_discovers_the_env_config():
    code = (
        "from lerobot.utils.import_utils import register_third_party_plugins; register_third_party_plugins();"
        "from lerobot.envs.configs import EnvConfig; c = "
        "EnvConfig.get_choice_class('gfvla_blocks')(task='letter_L');"
        "print(c.gym_id, c.gym_kwargs['max_episode_steps']); print(sorted(c.features))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "lerobot_env_gfvla/GfvlaBlocks-v0" in r.stdout and "observation.images.top" in r.stdout
    # the keys become dataset features under --eval.recording=true, which cannot hold a '/'
    assert "/" not in r.stdout.strip().splitlines()[-1]


def _tiny_act(path: Path) -> None:
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.act.processor_act import make_act_pre_post_processors

    cfg = ACTConfig(
        input_features={
            "observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, 96, 128)),
            "observation.state": PolicyFeature(FeatureType.STATE, (14,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (14,))},
        dim_model=32,
        n_heads=2,
        dim_feedforward=64,
        n_encoder_layers=1,
        n_decoder_layers=1,
        chunk_size=5,
        n_action_steps=5,
        use_vae=False,
        pretrained_backbone_weights=None,
        device="cpu",
        push_to_hub=False,
    )
    torch.manual_seed(0)
    policy = ACTPolicy(cfg)
    stats = {
        "observation.state": {"mean": torch.zeros(14), "std": torch.ones(14)},
        "action": {"mean": torch.zeros(14), "std": torch.ones(14)},
        "observation.images.top": {"mean": torch.full((3, 1, 1), 0.5), "std": torch.full((3, 1, 1), 0.25)},
    }
    pre, post = make_act_pre_post_processors(cfg, dataset_stats=stats)
    for thing in (policy, pre, post):
        thing.save_pretrained(path)


@pytest.mark.slow
def test_lerobot_eval_writes_eval_info(tmp_path):
    ckpt = tmp_path / "act"
    _tiny_act(ckpt)
    out = tmp_path / "eval"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [
        str(Path(sys.executable).with_name("lerobot-eval")),
        f"--policy.path={ckpt}",
        "--env.type=gfvla_blocks",
        "--env.task=single_hand_move",
        "--env.observation_height=96",
        "--env.observation_width=128",
        "--env.episode_length=4",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--policy.device=cpu",
        f"--output_dir={out}",
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=400, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1 and "pc_success" in info["overall"]
    assert info["per_task"][0]["task_group"] == "gfvla_blocks"
    assert (out / "videos" / "gfvla_blocks_0" / "eval_episode_0.mp4").stat().st_size > 0
