"""Bad GF-VLA configurations and inputs fail with one line naming the input and the fix."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from conftest import one_line_error
from lerobot.configs import FeatureType, PolicyFeature
from policy_helpers import TINY, tiny_config, tiny_policy

from lerobot_policy_gfvla import GfvlaConfig
from lerobot_policy_gfvla.errors import GfvlaPolicyError
from lerobot_policy_gfvla.graph_tokens import SCENE_GRAPH_KEY, entities_from_encoding_size


@pytest.mark.parametrize(
    "overrides, needles",
    [
        ({"head_schedule": "sometimes"}, ["--policy.head_schedule='sometimes'", "alternate"]),
        ({"n_action_steps": 9, "chunk_size": 4}, ["--policy.n_action_steps=9", "--policy.chunk_size=4"]),
        ({"hidden_size": 30, "num_attention_heads": 4}, ["--policy.hidden_size=30", "divisible"]),
        ({"plan_fields": "some"}, ["--policy.plan_fields='some'", "core"]),
        ({"action_stride": 0}, ["--policy.action_stride=0", "positive"]),
        ({"scheduler_warmup_steps": -1}, ["--policy.scheduler_warmup_steps=-1", "0 or more"]),
        ({"scheduler_anneal_fraction": 0.0}, ["--policy.scheduler_anneal_fraction=0.0", "(0, 1]"]),
    ],
)
def test_bad_values_are_one_line(overrides, needles):
    one_line_error(GfvlaPolicyError, lambda: GfvlaConfig(**{**TINY, **overrides}), *needles)


def test_scene_graph_required_unless_use_graph_is_off_and_its_length_checked():
    cfg = tiny_config()
    del cfg.input_features[SCENE_GRAPH_KEY]
    one_line_error(GfvlaPolicyError, cfg.validate_features, SCENE_GRAPH_KEY, "--policy.use_graph=false")
    cfg = tiny_config(use_graph=False)
    del cfg.input_features[SCENE_GRAPH_KEY]
    cfg.validate_features()
    assert entities_from_encoding_size(8 * 12 + 4 * 144) == 12
    one_line_error(GfvlaPolicyError, lambda: entities_from_encoding_size(61), "length 61", "8N + 4N^2")


def test_scene_graph_is_kept_out_of_normalization():
    from lerobot_policy_gfvla.processor_gfvla import make_gfvla_pre_post_processors

    cfg = tiny_config()
    pre, _ = make_gfvla_pre_post_processors(cfg, dataset_stats=None)
    normalizer = [s for s in pre.steps if type(s).__name__ == "NormalizerProcessorStep"][0]
    assert SCENE_GRAPH_KEY not in normalizer.features and "observation.state" in normalizer.features
    assert cfg.scene_graph_dim == 8 * 5 + 4 * 25


def test_dataset_rate_must_match_the_control_rate():
    from lerobot_policy_gfvla.modeling_gfvla import GfvlaPolicy

    meta = SimpleNamespace(fps=30, root="/nonexistent")
    one_line_error(
        GfvlaPolicyError,
        lambda: GfvlaPolicy(tiny_config(), dataset_meta=meta),
        "30 fps",
        "--policy.action_stride=6",
        "--fps 5",
    )
    assert tiny_config(action_stride=6).action_delta_indices == [0, 6, 12, 18]


def test_pretrained_backbone_that_cannot_be_loaded_is_one_line(tmp_path):
    from lerobot_policy_gfvla.modeling_gfvla import GfvlaPolicy

    for name in (str(tmp_path / "no_such_model"), "meta-llama/Llama-2-7b-hf"):  # offline in tests
        one_line_error(
            GfvlaPolicyError,
            lambda name=name: GfvlaPolicy(tiny_config(backbone=name)),
            f"--policy.backbone={name!r}",
        )
    assert tiny_config(backbone="x").trains_backbone is False and tiny_config().trains_backbone is True


def test_lerobot_peft_wrapping_is_refused():
    p = tiny_policy()
    one_line_error(
        GfvlaPolicyError,
        lambda: p.wrap_with_peft(peft_cli_overrides={"method_type": "LORA"}),
        "--peft",
        "--policy.lora_r",
    )


def test_instruction_too_long_and_missing_task_are_one_line():
    import torch

    from lerobot_policy_gfvla.processor_gfvla import make_gfvla_pre_post_processors

    pre, _ = make_gfvla_pre_post_processors(tiny_config(max_instruction_len=8), dataset_stats=None)
    obs = {"observation.state": torch.zeros(14)}
    one_line_error(
        GfvlaPolicyError,
        lambda: pre({**obs, "task": "a much longer instruction"}),
        "--policy.max_instruction_len=8",
    )
    one_line_error(GfvlaPolicyError, lambda: pre(obs), "task")
    out = pre({**obs, "task": "move"})
    assert out["observation.language.tokens"].tolist() == [[ord(c) + 3 for c in "move"]]


def test_state_is_required():
    cfg = tiny_config()
    del cfg.input_features["observation.state"]
    one_line_error(GfvlaPolicyError, cfg.validate_features, "observation.state")
    cfg = tiny_config()
    cfg.input_features["observation.images.bad"] = PolicyFeature(type=FeatureType.VISUAL, shape=(1, 8, 8))
    one_line_error(GfvlaPolicyError, cfg.validate_features, "observation.images.bad")
