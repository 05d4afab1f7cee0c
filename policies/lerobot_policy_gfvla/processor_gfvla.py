"""`make_gfvla_pre_post_processors`: rename -> batch -> byte tokenizer -> device -> normalize; unnormalize -> cpu.

`observation.scene_graph` is not among the config's input features (validate_features keeps it aside), so the
normalizer passes it through untouched: most of its entries have zero variance, and mean/std normalization would
multiply any change in them by about 1e8. The state and the environment state are normalized with statistics whose
scale is floored at `--policy.input_std_floor` (gfvla_dataset/stats_guard.py): their constant components (roll and
pitch, an idle arm) would otherwise turn a millimetre into tens of standard deviations. The guarded statistics are
what the normalizer saves with the checkpoint, so evaluation uses the same.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import torch
from lerobot.configs import FeatureType, PipelineFeatureType, PolicyFeature
from lerobot.lerobot_types import TransitionKey
from lerobot.processor import (
    ObservationProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)
from lerobot.utils.constants import OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS

from gfvla_dataset.stats_guard import GUARDED_INPUTS, guard_stats
from lerobot_policy_gfvla import byte_tokens
from lerobot_policy_gfvla.configuration_gfvla import GfvlaConfig
from lerobot_policy_gfvla.errors import GfvlaPolicyError


@ProcessorStepRegistry.register(name="gfvla_byte_tokenizer")
@dataclass
class GfvlaByteTokenizerStep(ObservationProcessorStep):
    """The task string(s) -> byte token ids and mask (`observation.language.tokens` / `.attention_mask`), padded to
    the longest in the batch. Built in code, so a pipeline reloaded from JSON needs no tokenizer files."""

    max_length: int = 128
    task_key: str = "task"

    def observation(self, observation: dict) -> dict:
        data = self.transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}
        task = data.get(self.task_key)
        if isinstance(task, str):
            task = [task]
        if not isinstance(task, (list, tuple)) or not all(isinstance(t, str) for t in task):
            raise GfvlaPolicyError(
                f"GF-VLA needs the task instruction under {self.task_key!r} (a string per "
                f"sample); got {type(task).__name__}"
            )
        seqs = [byte_tokens.encode(t) for t in task]
        longest = max(len(s) for s in seqs)
        if longest > self.max_length:
            raise GfvlaPolicyError(
                f"an instruction is {longest} bytes, over --policy.max_instruction_len="
                f"{self.max_length}; raise it"
            )
        ids, mask = byte_tokens.pad_right(seqs)
        observation = dict(observation)
        observation[OBS_LANGUAGE_TOKENS] = ids
        observation[OBS_LANGUAGE_ATTENTION_MASK] = mask
        return observation

    def get_config(self) -> dict[str, Any]:
        return {"max_length": self.max_length, "task_key": self.task_key}

    def transform_features(self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]):
        obs = features[PipelineFeatureType.OBSERVATION]
        for key in (OBS_LANGUAGE_TOKENS, OBS_LANGUAGE_ATTENTION_MASK):
            obs.setdefault(key, PolicyFeature(type=FeatureType.LANGUAGE, shape=(self.max_length,)))
        return features


log = logging.getLogger(__name__)


def guarded_input_stats(config: GfvlaConfig, dataset_stats: dict | None) -> dict | None:
    """The dataset's statistics with the inputs' scale floored at config.input_std_floor (none: unchanged).
    A pipeline reloaded from a checkpoint gets its saved (already guarded) statistics, not these."""
    if dataset_stats is None or not config.input_std_floor:
        return dataset_stats
    keys = [k for k in GUARDED_INPUTS if k in config.input_features]
    guarded, raised = guard_stats(dataset_stats, floor=config.input_std_floor, keys=keys)
    if raised:
        log.info(
            "GF-VLA: %d input components have a std below --policy.input_std_floor=%g and are normalized "
            "with the floor instead: %s",
            len(raised),
            config.input_std_floor,
            ", ".join(f"{c.feature}[{c.index}]" for c in raised),
        )
    return guarded


def make_gfvla_pre_post_processors(
    config: GfvlaConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    config.validate_features()  # sets the scene graph aside before the normalizer reads the input features
    s = make_default_policy_processor_steps(config, guarded_input_stats(config, dataset_stats))
    return make_policy_processor_pipelines(
        input_steps=[
            s.rename_observations,
            s.add_batch_dim,
            GfvlaByteTokenizerStep(max_length=config.max_instruction_len),
            s.to_device,
            s.normalize,
        ],
        output_steps=[s.unnormalize, s.to_cpu],
    )
