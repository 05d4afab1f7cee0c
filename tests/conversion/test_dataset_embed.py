"""A dataset written without videos stores its camera frames as PNG bytes inside the parquet files (LeRobot's
per-episode `embed_images`, which the writer runs whenever a feature needs it: here the images), not as paths
to the emptied staging folder."""

from __future__ import annotations

import dataclasses

import pyarrow.parquet as pq
import pytest

from fixtures.datasets import CONFIG, analyze, make_episode, spec
from gfvla_conversion.write.writer import EnrichedDatasetWriter

pytestmark = pytest.mark.timeout(180)


def test_image_dataset_embeds_png_bytes(tmp_path):
    s = dataclasses.replace(spec(depth=False), use_videos=False)
    out = tmp_path / "images"
    with EnrichedDatasetWriter(out, s, engine_config=CONFIG) as w:
        for seed in (0, 1):
            ep = make_episode(seed)
            w.add_episode(ep, analyze(ep.tracks))
    files = sorted((out / "data").rglob("*.parquet"))
    assert files
    for f in files:
        img = pq.read_table(f).column("observation.images.top").to_pylist()
        assert img and all(v["bytes"] and v["bytes"][:8] == b"\x89PNG\r\n\x1a\n" for v in img)
