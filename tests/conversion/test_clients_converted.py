"""Real clients accept the output of `gfvla convert trials` (an aggregate of shard datasets: concatenated
videos and data files): LeRobotDataset yields the documented keys in a DataLoader, lerobot-train (tiny ACT,
cpu) runs two steps, lerobot-dataset-viz --save 1 writes an .rrd of the second episode. (Merging two converted
datasets with lerobot-edit-dataset is covered in test_dataset_tools.py.)"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fixtures.cli import cli
from fixtures.sources import TOPIC_MAP, make_bags
from gfvla_conversion.common import schema as S

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]
ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}


def exe(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    bags = make_bags(tmp_path_factory.mktemp("bags"), n=2, duration=1.0)
    out = tmp_path_factory.mktemp("conv") / "trials"
    cli(
        "convert",
        "trials",
        bags,
        "--out",
        out,
        "--map",
        TOPIC_MAP,
        "--repo-id",
        "local/trials",
        "--no-progress",
    )
    return out


def test_dataloader_yields_documented_keys(trials):
    import torch
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/trials", root=trials, video_backend="pyav")
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, shuffle=False)))
    for key in (
        S.STATE,
        S.ACTION,
        S.ENV_STATE,
        S.GRAPH_ENCODING,
        "observation.images.top",
        S.GF_ENTROPY,
        S.GF_MI,
        S.GF_RELATION,
        S.GF_PRIMITIVE_INDEX,
        S.GF_SUBTASK_INDEX,
    ):
        assert isinstance(batch[key], torch.Tensor) and batch[key].shape[0] == 4, key
    for key in S.GF_STRING_COLUMNS:
        assert isinstance(batch[key], list) and isinstance(batch[key][0], str), key
    assert batch["observation.images.top"].shape[1:] == (3, 16, 24)


def test_lerobot_train_act_two_steps(trials, tmp_path):
    out = tmp_path / "train"
    r = subprocess.run(
        [
            exe("lerobot-train"),
            "--dataset.repo_id=local/trials",
            f"--dataset.root={trials}",
            "--dataset.video_backend=pyav",
            "--policy.type=act",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--policy.pretrained_backbone_weights=null",
            "--policy.chunk_size=5",
            "--policy.n_action_steps=5",
            "--policy.dim_model=32",
            "--policy.dim_feedforward=64",
            "--policy.n_encoder_layers=1",
            "--policy.n_decoder_layers=1",
            "--steps=2",
            "--batch_size=2",
            "--num_workers=0",
            "--save_freq=2",
            "--env_eval_freq=0",
            f"--output_dir={out}",
        ],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=240,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").exists()


def test_lerobot_dataset_viz_saves_an_rrd(trials, tmp_path):
    r = subprocess.run(
        [
            exe("lerobot-dataset-viz"),
            "--repo-id",
            "local/trials",
            "--root",
            str(trials),
            "--episode-index",
            "1",
            "--save",
            "1",
            "--output-dir",
            str(tmp_path),
            "--num-workers",
            "0",
        ],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=240,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "local_trials_episode_1.rrd").stat().st_size > 0
