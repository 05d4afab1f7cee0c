"""Tiny GF-VLA configurations and batches for the policy tests (a few hundred thousand parameters, CPU seconds)."""

from __future__ import annotations

import json

import numpy as np
import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.utils.constants import (
    ACTION,
    OBS_ENV_STATE,
    OBS_LANGUAGE_ATTENTION_MASK,
    OBS_LANGUAGE_TOKENS,
    OBS_STATE,
)

from gfvla_data.scene_graph import Edge, Node, SceneGraph, encode_graph, make_encoding
from lerobot_policy_gfvla import GfvlaConfig, byte_tokens
from lerobot_policy_gfvla.graph_tokens import SCENE_GRAPH_KEY

# One thread: these models are tiny, and on a shared 2-core machine a second thread mostly waits (measured 15x
# slower decoding with two threads under load).
torch.set_num_threads(1)

ROSTER = ("left_gripper", "right_gripper", "red_cube", "blue_cube")
ENCODING = make_encoding(ROSTER, max_entities=5)  # one padding slot
CAMERA = "observation.images.top"
TINY = dict(
    device="cpu",
    push_to_hub=False,
    hidden_size=32,
    num_hidden_layers=2,
    num_attention_heads=2,
    intermediate_size=64,
    chunk_size=4,
    n_action_steps=2,
    image_height=24,
    image_width=32,
    image_token_rows=2,
    image_token_cols=2,
    max_plan_len=128,
    plan_every=2,
)
ONE_STEP_PLAN = {
    "schema": "gfvla.plan/1",
    "task": "t",
    "final_analysis": "one block",
    "steps": [
        {
            "node": "PickObjDual",
            "param": {"left": None, "right": "red_cube"},
            "reason": "moves together",
            "verify": "held",
        }
    ],
}


def tiny_config(**overrides) -> GfvlaConfig:
    cfg = GfvlaConfig(**{**TINY, **overrides})
    cfg.input_features = {
        OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(14,)),
        OBS_ENV_STATE: PolicyFeature(type=FeatureType.ENV, shape=(6,)),
        SCENE_GRAPH_KEY: PolicyFeature(type=FeatureType.STATE, shape=(ENCODING.size,)),
        CAMERA: PolicyFeature(type=FeatureType.VISUAL, shape=(3, 24, 32)),
    }
    cfg.output_features = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(14,))}
    return cfg


def graph_vector(edges=(("right_gripper", "red_cube", "coupled_motion"),), cube_x: float = 0.1) -> np.ndarray:
    nodes = [
        Node("left_gripper", "hand", "hand", (-0.2, 0.0, 0.2, 0, 0, 0)),
        Node("right_gripper", "hand", "hand", (0.2, 0.0, 0.2, 0, 0, 0)),
        Node("red_cube", "object", "cube", (cube_x, 0.1, 0.025, 0, 0, 0.3)),
        Node("blue_cube", "object", "cube", (-0.1, 0.1, 0.025, 0, 0, 0)),
    ]
    g = SceneGraph(0, 0.0, nodes, [Edge(s, t, r) for s, t, r in edges])
    return encode_graph(g, ENCODING)


def batch(
    b: int = 2, tasks: list[str] | None = None, seed: int = 0, graphs: list[np.ndarray] | None = None
) -> dict:
    """A preprocessed batch (normalized values, tokenized task) of `b` samples of episode 0."""
    gen = torch.Generator().manual_seed(seed)
    tasks = tasks or ["move the red block"] * b
    ids, mask = byte_tokens.pad_right([byte_tokens.encode(t) for t in tasks])
    graphs = graphs or [graph_vector()] * b
    return {
        OBS_STATE: torch.randn(b, 14, generator=gen),
        OBS_ENV_STATE: torch.randn(b, 6, generator=gen),
        SCENE_GRAPH_KEY: torch.as_tensor(np.stack(graphs)),
        CAMERA: torch.rand(b, 3, 24, 32, generator=gen),
        OBS_LANGUAGE_TOKENS: ids,
        OBS_LANGUAGE_ATTENTION_MASK: mask,
        ACTION: torch.randn(b, 4, 14, generator=gen),
        f"{ACTION}_is_pad": torch.zeros(b, 4, dtype=torch.bool),
        "episode_index": torch.zeros(b, dtype=torch.long),
    }


def tiny_policy(plan: dict | None = ONE_STEP_PLAN, seed: int = 0, **overrides):
    """A tiny policy; `plan` becomes episode 0's plan target (what read_episode_plans gives for a dataset)."""
    from lerobot_policy_gfvla.modeling_gfvla import GfvlaPolicy
    from lerobot_policy_gfvla.plan_targets import plan_target_text

    torch.manual_seed(seed)
    cfg = tiny_config(**overrides)
    policy = GfvlaPolicy(cfg)
    if plan is not None and cfg.use_cot:
        texts = {0: plan_target_text(json.loads(json.dumps(plan)), cfg.plan_fields)}
        policy.plans = policy._plan_ids(texts)
        if policy.plan_steps:  # the node rows a dataset's plans give
            policy._init_plan_steps(cfg, texts, policy.backbone.hidden_size)
    return policy
