"""LeRobot's own command-line tools accept a gfvla dataset as written: lerobot-dataset-viz and lerobot-train."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from dataset_fixtures import CONFIG, analyze, make_episode, spec
from gfvla_conversion.writer import DatasetWriter

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]
ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}


def exe(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "carry"
    with DatasetWriter(out, spec(depth=False), engine_config=CONFIG) as w:
        for s in range(2):
            ep = make_episode(s)
            w.add_episode(ep, analyze(ep.tracks))
    assert not (out / "images").exists()  # no staging leftovers
    return out


def test_lerobot_dataset_viz_saves_an_rrd(dataset, tmp_path):
    r = subprocess.run([exe("lerobot-dataset-viz"), "--repo-id", "local/carry", "--root", str(dataset),
                        "--episode-index", "1", "--save", "1", "--output-dir", str(tmp_path), "--num-workers", "0"],
                       capture_output=True, text=True, env=ENV, timeout=200)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "local_carry_episode_1.rrd").stat().st_size > 0


def test_lerobot_train_two_steps(dataset, tmp_path):
    out = tmp_path / "train"
    r = subprocess.run([
        exe("lerobot-train"), "--dataset.repo_id=local/carry", f"--dataset.root={dataset}",
        "--dataset.video_backend=pyav", "--policy.type=act", "--policy.device=cpu", "--policy.push_to_hub=false",
        "--policy.pretrained_backbone_weights=null", "--policy.chunk_size=5", "--policy.n_action_steps=5",
        "--policy.dim_model=32", "--policy.dim_feedforward=64", "--policy.n_encoder_layers=1",
        "--policy.n_decoder_layers=1", "--steps=2", "--batch_size=2", "--num_workers=0", "--save_freq=2",
        "--env_eval_freq=0", f"--output_dir={out}",
    ], capture_output=True, text=True, env=ENV, timeout=220)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").exists()
