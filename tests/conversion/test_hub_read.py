"""Reading a dataset by its Hub repo id: `gfvla validate | view | plot | score | enrich` resolve
`user/name[@rev]` through huggingface_hub's real `snapshot_download` into LeRobot's cache, here a cache laid
out as snapshot_download leaves it (hub_fixtures.write_snapshot_cache). Offline (the tests' HF_HUB_OFFLINE=1)
they read the cache or say in one line that the dataset is not cached; with the network down (a closed port)
likewise."""

from __future__ import annotations

import json
import socket

import pytest
from conftest import one_line_error

from fixtures.hub import folder_files, write_demo_dataset, write_snapshot_cache
from gfvla_cli.main import main
from gfvla_conversion.hub.dataset_source import DEFAULT_REVISION, lerobot_hub_cache, resolve_dataset
from gfvla_data.errors import GfvlaError

pytestmark = pytest.mark.timeout(300)
REPO = "me/demos"
COMMIT = "0123456789abcdef0123456789abcdef01234567"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_demo_dataset(tmp_path_factory.mktemp("read") / "demos")


@pytest.fixture
def cached(dataset, tmp_path, monkeypatch):
    """The dataset in LeRobot's Hub cache under $HF_LEROBOT_HOME (a fresh one per test) at tag v3.0 and main."""
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "lerobot_home"))
    assert lerobot_hub_cache() == tmp_path / "lerobot_home" / "hub"
    return write_snapshot_cache(
        lerobot_hub_cache(), REPO, folder_files(dataset), COMMIT, refs=("v3.0", "main")
    )


def last_line(text: str) -> str:
    return text.strip().splitlines()[-1]


def test_a_repo_id_resolves_to_the_cached_snapshot_with_its_commit_pinned(cached):
    src = resolve_dataset(REPO, announce=False)
    assert src.root == cached and src.commit == COMMIT and src.revision == DEFAULT_REVISION == "v3.0"
    assert src.to_dict() == {"repo_id": REPO, "revision": "v3.0", "commit": COMMIT, "path": str(cached)}
    assert src.name == "demos"
    assert resolve_dataset(f"{REPO}@main", announce=False).commit == COMMIT
    assert resolve_dataset(f"hf://datasets/{REPO}@{COMMIT}", announce=False).root == cached


def test_validate_view_and_plot_take_a_repo_id(cached, tmp_path, monkeypatch, capsys):
    assert main(["validate", REPO, "--quiet"]) == 0
    err = capsys.readouterr().err
    assert f"{REPO}: revision v3.0 = commit {COMMIT}" in err and f"{REPO}: OK" in err
    assert main(["validate", f"hf://datasets/{REPO}@main", "--quiet", "--no-videos"]) == 0
    assert f"{REPO}: revision main = commit {COMMIT}" in capsys.readouterr().err
    monkeypatch.chdir(tmp_path)
    assert main(["view", REPO, "--episode", "1", "--no-progress"]) == 0
    assert (tmp_path / "demos_episode_1.rrd").stat().st_size > 1000  # named after the repo, not the commit
    assert main(["plot", REPO, "--episode", "0", "--out", str(tmp_path / "fig.png")]) == 0
    assert (tmp_path / "fig.png").read_bytes()[:4] == b"\x89PNG"


def test_score_takes_a_repo_id(cached, capsys):
    # the fixture's sources (/data/demo_*.mp4) have no ground truth: the refusal comes from scoring the snapshot
    assert main(["score", REPO]) == 2
    err = capsys.readouterr().err
    assert f"commit {COMMIT}" in err and "no ground_truth" in last_line(err)


def test_enrich_takes_a_repo_id_and_records_the_revision(tmp_path, monkeypatch):
    import numpy as np
    import pyarrow.parquet as pq
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets import LeRobotDataset

    from fixtures.datasets import FPS, H, T, W, carry_tracks
    from gfvla_conversion.common import schema as S
    from gfvla_data.tracks import write_tracks

    ds = LeRobotDataset.create(
        "local/rec",
        fps=FPS,
        root=tmp_path / "rec",
        use_videos=True,
        rgb_encoder=RGBEncoderConfig(vcodec="h264", preset="ultrafast"),
        features={
            "observation.state": {"dtype": "float32", "shape": (2,), "names": ["a", "b"]},
            "action": {"dtype": "float32", "shape": (2,), "names": ["a", "b"]},
            "observation.images.front": {
                "dtype": "video",
                "shape": (H, W, 3),
                "names": ["height", "width", "channels"],
            },
        },
    )
    rng = np.random.default_rng(0)
    for _ in range(T):
        ds.add_frame(
            {
                "observation.state": rng.random(2, dtype=np.float32),
                "action": rng.random(2, dtype=np.float32),
                "observation.images.front": rng.integers(0, 255, (H, W, 3), dtype=np.uint8),
                "task": "carry",
            }
        )
    ds.save_episode()
    ds.finalize()
    (tmp_path / "tracks").mkdir()
    write_tracks(carry_tracks(), tmp_path / "tracks" / "episode_0.parquet")
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "home"))
    write_snapshot_cache(lerobot_hub_cache(), "lab/rec", folder_files(tmp_path / "rec"), COMMIT)
    out = tmp_path / "enriched"
    assert main(["enrich", "lab/rec", "--tracks", str(tmp_path / "tracks"), "--out", str(out)]) == 0
    row = pq.read_table(sorted((out / "data").rglob("*.parquet"))[0], columns=[S.GF_PROVENANCE]).to_pylist()[
        0
    ]
    source = json.loads(row[S.GF_PROVENANCE])["metadata"]["dataset_source"]
    assert source["repo_id"] == "lab/rec" and source["revision"] == "v3.0" and source["commit"] == COMMIT


def test_offline_and_not_cached_is_one_line(cached, capsys):
    one_line_error(
        GfvlaError,
        lambda: resolve_dataset("me/other"),
        "me/other@v3.0",
        "not in the cache",
        "HF_HUB_OFFLINE=1",
    )
    one_line_error(GfvlaError, lambda: resolve_dataset(f"{REPO}@v9"), f"{REPO}@v9", "not in the cache")
    assert main(["validate", "me/other"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("gfvla validate: error: me/other@v3.0")
    # a path-shaped argument that is no folder here says both
    one_line_error(
        GfvlaError, lambda: resolve_dataset("data/nothing"), "no folder data/nothing here", "not in the cache"
    )


def test_a_partly_cached_dataset_is_one_line(cached):
    from fixtures.hub import write_tree_listing

    # the repo's listing names a video file the snapshot lacks (e.g. LeRobot fetched only meta/ before)
    sizes = {p.relative_to(cached).as_posix(): p.stat().st_size for p in cached.rglob("*") if p.is_file()}
    sizes["videos/observation.images.top/chunk-000/file-001.mp4"] = 10
    write_tree_listing(cached.parent.parent, COMMIT, sizes)
    one_line_error(
        GfvlaError, lambda: resolve_dataset(REPO), REPO, "only part of the dataset is in the cache", "online"
    )


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_network_down_reads_the_cache_or_says_so(cached, monkeypatch):
    from huggingface_hub import constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setattr(constants, "ENDPOINT", f"http://127.0.0.1:{_closed_port()}")
    assert resolve_dataset(REPO, announce=False).commit == COMMIT  # the cached revision serves
    one_line_error(
        GfvlaError,
        lambda: resolve_dataset("me/other"),
        "me/other@v3.0",
        "the Hub cannot be reached",
        "network down",
    )


def test_an_existing_folder_wins_over_a_repo_id(dataset, tmp_path, monkeypatch):
    import shutil

    shutil.copytree(dataset, tmp_path / "me" / "demos")
    monkeypatch.chdir(tmp_path)
    src = resolve_dataset(REPO)
    assert not src.is_hub and src.root.resolve() == (tmp_path / "me" / "demos").resolve()
