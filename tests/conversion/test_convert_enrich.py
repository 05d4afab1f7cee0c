"""gfvla enrich: a plain LeRobot dataset (as lerobot-record writes it) plus per-episode tracks becomes a new
dataset with the gfvla columns, language rows and episode columns; the input is unchanged; refusals are one line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fixtures.cli import cli
from fixtures.datasets import FPS, H, T, W, carry_tracks
from gfvla_conversion.common import schema as S
from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import write_tracks

pytestmark = pytest.mark.timeout(180)
ROSTER = (
    "entities:\n  hands: [{name: left_hand}, {name: right_hand}]\n"
    "  objects: [{name: red_cube}, {name: blue_cube}]\n"
)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets import LeRobotDataset

    d = tmp_path_factory.mktemp("rec")
    feats = {
        "observation.state": {"dtype": "float32", "shape": (6,), "names": [f"j{i}" for i in range(6)]},
        "action": {"dtype": "float32", "shape": (6,), "names": [f"j{i}" for i in range(6)]},
        "observation.images.front": {
            "dtype": "video",
            "shape": (H, W, 3),
            "names": ["height", "width", "channels"],
        },
    }
    ds = LeRobotDataset.create(
        "local/rec",
        fps=FPS,
        features=feats,
        root=d / "rec",
        use_videos=True,
        rgb_encoder=RGBEncoderConfig(vcodec="h264", preset="ultrafast"),
    )
    rng = np.random.default_rng(0)
    (d / "tracks").mkdir()
    for e in range(3):
        for _ in range(T):
            ds.add_frame(
                {
                    "observation.state": rng.random(6, dtype=np.float32),
                    "action": rng.random(6, dtype=np.float32),
                    "observation.images.front": rng.integers(0, 255, (H, W, 3), dtype=np.uint8),
                    "task": f"put the red cube by the blue cube {e}",
                }
            )
        ds.save_episode()
        write_tracks(carry_tracks(0.01 * e), d / "tracks" / f"episode_{e:06d}.parquet")
    ds.finalize()
    (d / "roster.yaml").write_text(ROSTER)
    return d


def test_enrich_adds_the_columns(recorded, tmp_path):
    from lerobot.datasets import LeRobotDataset

    before = sorted(p.name for p in (recorded / "rec").rglob("*"))
    out = tmp_path / "enriched"
    cli(
        "enrich",
        recorded / "rec",
        "--tracks",
        recorded / "tracks",
        "--out",
        out,
        "--entities",
        recorded / "roster.yaml",
    )
    assert sorted(p.name for p in (recorded / "rec").rglob("*")) == before  # the input is untouched
    ds = LeRobotDataset("local/enriched", root=out, video_backend="pyav")
    assert ds.meta.total_episodes == 3 and len(ds) == 3 * T
    item = ds[T + 12]
    assert item["observation.state"].shape == (6,) and item["observation.images.front"].shape == (3, H, W)
    for key in (S.GRAPH_ENCODING, S.ENV_STATE, S.GF_SCENE_GRAPH, S.GF_ENTROPY, S.GF_PLAN, S.GF_RELATION):
        assert key in item, key
    assert json.loads(item[S.GF_SCENE_GRAPH])["frame_index"] == 12
    assert json.loads(item[S.GF_PLAN])["task"] == "put the red cube by the blue cube 1"
    assert item["language_persistent"][0]["style"] == "plan"
    assert ds.meta.episodes[2]["gf.source"].endswith("episode_000002.parquet")
    assert S.GF_ENTROPY in ds.meta.stats  # stats recomputed for the new numeric columns
    from gfvla_conversion.check.validate import has_errors, validate_dataset

    assert not has_errors(validate_dataset(out, check_videos=False))
    with pytest.raises(GfvlaError, match="already has gfvla columns"):
        cli("enrich", out, "--tracks", recorded / "tracks", "--out", tmp_path / "again")


def test_missing_tracks_fail_or_drop(recorded, tmp_path):
    tracks = tmp_path / "tracks"
    tracks.mkdir()
    for e in (0, 2):
        (tracks / f"episode_{e}.parquet").write_bytes(
            (recorded / "tracks" / f"episode_{e:06d}.parquet").read_bytes()
        )
    with pytest.raises(GfvlaError, match="no episode_1.parquet"):
        cli(
            "enrich",
            recorded / "rec",
            "--tracks",
            tracks,
            "--out",
            tmp_path / "o",
            "--entities",
            recorded / "roster.yaml",
        )
    assert not (tmp_path / "o").exists() and not (tmp_path / "o.partial").exists()
    cli(
        "enrich",
        recorded / "rec",
        "--tracks",
        tracks,
        "--out",
        tmp_path / "o",
        "--entities",
        recorded / "roster.yaml",
        "--on-error",
        "skip",
    )
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/o", root=tmp_path / "o", video_backend="pyav")
    assert ds.meta.total_episodes == 2
    assert json.loads(ds[T][S.GF_PLAN])["task"].endswith("blue cube 2")  # episode 2 is now episode 1
    with pytest.raises(GfvlaError, match="already exists"):
        cli("enrich", recorded / "rec", "--tracks", tracks, "--out", tmp_path / "o")
    (tracks / "episode_7.parquet").write_bytes(b"")
    with pytest.raises(GfvlaError, match="episode 7 is not in"):
        cli("enrich", recorded / "rec", "--tracks", tracks, "--out", tmp_path / "p", "--on-error", "skip")
