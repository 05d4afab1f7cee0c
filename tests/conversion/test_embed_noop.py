"""LeRobot's per-episode `embed_images` skipped where it changes nothing (`embed_noop`): the same parquet
rows, schema and HF features as LeRobot's own map writes (the map's cache fingerprint is the one difference),
the map still run whenever a feature holds images, and gfvla's writer using it."""

from __future__ import annotations

import dataclasses
import json

import datasets
import numpy as np
import pyarrow.parquet as pq
import pytest

from fixtures.datasets import CONFIG, analyze, make_episode, spec
from gfvla_conversion import lerobot_changes
from gfvla_conversion.lerobot_changes import embed_noop

pytestmark = pytest.mark.timeout(240)


def _write(root, images: bool) -> list:
    from lerobot.datasets import LeRobotDataset

    feats = {
        "observation.state": {"dtype": "float32", "shape": (3,), "names": None},
        "action": {"dtype": "float32", "shape": (2,), "names": None},
    }
    if images:
        feats["observation.images.top"] = {
            "dtype": "image",
            "shape": (8, 10, 3),
            "names": ["height", "width", "channels"],
        }
    ds = LeRobotDataset.create("local/embed", fps=10, features=feats, root=root, use_videos=False)
    rng = np.random.default_rng(0)
    for _ in range(2):
        for _ in range(7):
            row = {
                "observation.state": rng.normal(size=3).astype(np.float32),
                "action": rng.normal(size=2).astype(np.float32),
                "task": "stack",
            }
            if images:
                row["observation.images.top"] = rng.integers(0, 255, (8, 10, 3), dtype=np.uint8)
            ds.add_frame(row)
        ds.save_episode()
    ds.finalize()
    return [pq.read_table(f) for f in sorted((root / "data").rglob("*.parquet"))]


def _hf_metadata(table) -> dict:
    return json.loads(table.schema.metadata[b"huggingface"])


@pytest.mark.parametrize("images", [False, True], ids=["numeric", "images"])
def test_same_parquet_files_as_lerobots_map(tmp_path, images):
    from lerobot.datasets import dataset_writer

    calls = []
    own = embed_noop.lerobot_embed_images()

    def counted(dataset):
        calls.append(len(dataset))
        return own(dataset)

    shipped = _write(tmp_path / "shipped", images)  # outside a conversion's switch: LeRobot's own map
    with lerobot_changes.installed(only=("embed_noop",)):
        assert dataset_writer.embed_images is embed_noop.embed_images_if_needed
        embed_noop._lerobot = counted  # LeRobot's function as the skip sees it, counted
        try:
            skipped = _write(tmp_path / "skipped", images)
        finally:
            embed_noop._lerobot = own
    assert dataset_writer.embed_images is own
    assert skipped and len(skipped) == len(shipped)
    for a, b in zip(shipped, skipped):
        assert a.equals(b) and a.schema.equals(b.schema)  # rows, column types, values
        ma, mb = _hf_metadata(a), _hf_metadata(b)
        assert ma["info"] == mb["info"]  # the HF features LeRobot's loader reads
        # LeRobot's map leaves its cache key for later `datasets` transforms; a skipped map leaves none
        assert set(ma) - set(mb) <= {"fingerprint"} and set(mb) <= set(ma)
        assert ("fingerprint" in mb) == images
    assert len(calls) == (2 if images else 0)  # run for images, skipped for numbers only


def test_needs_embed_finds_nested_image_features():
    f = datasets.Features
    assert not embed_noop.needs_embed(
        f({"a": datasets.Value("float32"), "b": datasets.Sequence(datasets.Value("int64"))})
    )
    assert embed_noop.needs_embed(f({"a": datasets.Image()}))
    assert embed_noop.needs_embed(f({"s": {"inner": datasets.Image()}}))
    assert embed_noop.needs_embed(f({"l": datasets.Sequence(datasets.Image())}))
    assert embed_noop.needs_embed(f({"l": [datasets.Image()]}))


def test_a_conversions_writer_skips_the_map_for_videos_only(tmp_path):
    from gfvla_conversion.write.writer import EnrichedDatasetWriter

    calls = []
    own = embed_noop.lerobot_embed_images()
    embed_noop._lerobot = lambda ds: calls.append(len(ds)) or own(ds)
    try:
        for name, use_videos in (("videos", True), ("images", False)):
            s = dataclasses.replace(spec(depth=False), use_videos=use_videos)
            with (
                lerobot_changes.installed(),
                EnrichedDatasetWriter(tmp_path / name, s, engine_config=CONFIG) as w,
            ):
                ep = make_episode(0)
                w.add_episode(ep, analyze(ep.tracks))
            assert len(calls) == (0 if use_videos else 1), (name, calls)
    finally:
        embed_noop._lerobot = own
