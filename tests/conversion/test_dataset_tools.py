"""What of the gfvla columns survives LeRobot's dataset tools, and `gfvla restore-meta` for what does not.

* merge (`lerobot-edit-dataset --operation.type merge`, the CLI users run): everything survives.
* delete_episodes / split: per-frame gf.* and language rows survive; the meta/episodes gf.* columns are dropped,
  `gfvla validate` warns, and `gfvla restore-meta` brings them back.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fixtures.datasets import CONFIG, T, analyze, make_episode, spec, validated
from gfvla_conversion.cli import add_parser
from gfvla_conversion.common import schema as S
from gfvla_conversion.write.writer import EnrichedDatasetWriter

pytestmark = pytest.mark.timeout(240)


def write(out: Path, seeds) -> Path:
    with EnrichedDatasetWriter(out, spec(depth=False), engine_config=CONFIG) as w:
        for s in seeds:
            ep = make_episode(s)
            w.add_episode(ep, analyze(ep.tracks))
    return out


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    base = tmp_path_factory.mktemp("tools")
    return write(base / "a", [0, 1]), write(base / "b", [2])


def load(root):
    from lerobot.datasets import LeRobotDataset

    return LeRobotDataset("local/x", root=root, video_backend="pyav")


def sources(ds) -> list[str]:
    return [
        json.loads(ds[int(ds.meta.episodes[i]["dataset_from_index"])][S.GF_PROVENANCE])["source"]
        for i in range(ds.meta.total_episodes)
    ]


def test_merge_with_lerobot_edit_dataset_keeps_our_columns(pair, tmp_path):
    a, b = pair
    out = tmp_path / "merged"
    exe = Path(sys.executable).with_name("lerobot-edit-dataset")
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    r = subprocess.run(
        [
            str(exe),
            "--new_repo_id",
            "local/merged",
            "--new_root",
            str(out),
            "--operation.type",
            "merge",
            "--operation.repo_ids",
            '["local/a","local/b"]',
            "--operation.roots",
            json.dumps([str(a), str(b)]),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=200,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert validated(out) == []
    ds = load(out)
    assert ds.meta.total_episodes == 3 and len(ds) == 3 * T
    assert sources(ds) == ["/data/demo_0.mp4", "/data/demo_1.mp4", "/data/demo_2.mp4"]
    assert [ds.meta.episodes[i]["gf.source"] for i in range(3)] == sources(ds)
    last = ds[2 * T + 5]
    assert json.loads(last[S.GF_SCENE_GRAPH])["frame_index"] == 5
    assert tuple(last[S.GF_RELATION].shape) == (8,)
    assert [r["style"] for r in last["language_persistent"]].count("plan") == 1


def test_delete_and_split_drop_episode_columns_and_restore_meta_brings_them_back(pair, tmp_path):
    from lerobot.datasets.dataset_tools import delete_episodes, split_dataset

    a, _ = pair
    kept = delete_episodes(load(a), [0], output_dir=tmp_path / "deleted", repo_id="local/deleted")
    root = Path(kept.root)
    assert "gf.plan" not in load(root).meta.episodes[0]  # LeRobot drops custom episode columns here
    findings = validated(root)
    assert [f.severity for f in findings] == ["warning"] and "gfvla restore-meta" in findings[0].message
    ds = load(root)
    assert sources(ds) == ["/data/demo_1.mp4"]  # per-frame constants survive, re-indexed
    assert ds[0]["language_persistent"] and ds[0]["episode_index"].item() == 0

    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["restore-meta", str(root)])
    assert args.func(args) == 0
    assert validated(root) == []
    assert load(root).meta.episodes[0]["gf.source"] == "/data/demo_1.mp4"

    parts = split_dataset(load(a), splits={"first": [0], "second": [1]}, output_dir=tmp_path / "split")
    second = Path(parts["second"].root)
    assert sources(load(second)) == ["/data/demo_1.mp4"]
    assert [f.severity for f in validated(second)] == ["warning"]
