"""SAM2 back-end: the real loading and masking path, run with a tiny randomly initialised model saved here.

A random model's masks mean nothing: this checks loading, prompting, tracking and 3D placement, not accuracy
(real accuracy needs real SAM2 weights).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from gfvla_conversion.perception.synthetic import default_scene, write_demo
from gfvla_conversion.readers.demos import read_demo
from gfvla_data.errors import GfvlaError

torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def tiny_sam2(tmp_path_factory):
    from transformers import Sam2Config, Sam2ImageProcessor, Sam2Model, Sam2Processor
    from transformers.models.sam2.configuration_sam2 import (
        Sam2HieraDetConfig,
        Sam2MaskDecoderConfig,
        Sam2PromptEncoderConfig,
        Sam2VisionConfig,
    )

    # Global attention must not sit on a stage's first (pooling) block: block 3 is stage 2's second.
    backbone = Sam2HieraDetConfig(
        hidden_size=16,
        num_attention_heads=1,
        blocks_per_stage=[1, 1, 2, 1],
        embed_dim_per_stage=[16, 32, 64, 128],
        num_attention_heads_per_stage=[1, 1, 1, 1],
        global_attention_blocks=[3],
        window_size_per_stage=[4, 4, 4, 4],
        image_size=[256, 256],
        window_positional_embedding_background_size=[4, 4],
    )
    vision = Sam2VisionConfig(
        backbone_config=backbone,
        backbone_channel_list=[128, 64, 32, 16],
        fpn_hidden_size=32,
        backbone_feature_sizes=[[64, 64], [32, 32], [16, 16]],
    )
    config = Sam2Config(
        vision_config=vision,
        prompt_encoder_config=Sam2PromptEncoderConfig(hidden_size=32, image_size=256, patch_size=16),
        mask_decoder_config=Sam2MaskDecoderConfig(
            hidden_size=32, num_attention_heads=2, mlp_dim=64, iou_head_hidden_dim=32
        ),
    )
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("sam2") / "tiny"
    Sam2Model(config).save_pretrained(path)
    Sam2Processor(image_processor=Sam2ImageProcessor(size={"height": 256, "width": 256})).save_pretrained(
        path
    )
    return path


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    folder = write_demo(default_scene(num_frames=4, seed=5), tmp_path_factory.mktemp("sam2demo") / "d")
    (folder / "sam2_prompts.json").write_text(
        json.dumps(
            {
                "camera": "top",
                "objects": {"red_cube": {"point": [320, 250], "label": "cube"}, "mug": {"point": [100, 100]}},
            }
        )
    )
    return folder


def test_tiny_model_runs_end_to_end(demo, tiny_sam2):
    ep = read_demo(
        demo,
        "sam2",
        backend_options={"sam2": {"checkpoint": str(tiny_sam2), "min_score": -1.0, "min_pixels": 1}},
    )
    tr = ep.tracks
    assert ep.perception == "sam2" and tr.names == ["red_cube", "mug"] and tr.num_frames == 4
    assert [e.label for e in tr.entities] == ["cube", "mug"] and tr.objects == [0, 1]
    assert ep.metadata["sam2"]["orientation_observed"] is False
    seen = tr.valid
    assert seen.any()  # min_score -1: every non-empty mask counts
    # Whatever a random model segments lies on the rendered scene: near the table plane, inside the view.
    assert np.all(np.abs(tr.position[seen][:, 2]) < 0.3) and np.all(np.abs(tr.position[seen][:, :2]) < 1.0)
    assert np.all(tr.orientation[seen] == 0.0)
    assert set(ep.detection_rate) == {"red_cube", "mug"}
    assert np.all(np.isfinite(ep.state))  # no hands: zeros, flagged invalid
    assert not ep.metadata["hand_valid"].any()


def test_strict_score_masks_everything(demo, tiny_sam2):
    ep = read_demo(demo, "sam2", backend_options={"sam2": {"checkpoint": str(tiny_sam2), "min_score": 2.0}})
    assert not ep.tracks.valid.any() and ep.detection_rate == {"red_cube": 0.0, "mug": 0.0}


def test_missing_checkpoint_is_a_clear_error(demo, tmp_path):
    with pytest.raises(GfvlaError, match="no checkpoint"):
        read_demo(demo, "sam2")
    with pytest.raises(GfvlaError, match="config.json missing") as err:
        read_demo(demo, "sam2", backend_options={"sam2": {"checkpoint": str(tmp_path)}})
    assert str(tmp_path) in str(err.value)
