"""Skip LeRobot's per-episode `embed_images` where it changes nothing.

LeRobot 0.6.1's `DatasetWriter._save_episode_data` runs `embed_images(ep_dataset)` on every episode: a
row-by-row `datasets.Dataset.map(embed_table_storage)` that rebuilds the HF features from the Arrow schema
once per row (about 0.8 ms a row for a trial's columns on a 2-core machine; `benchmarks/bench_embed_map.py`).
It exists to put the bytes of Image (and Audio, ...) features into the table. When no feature holds anything
to embed, nested ones included, which is every video dataset gfvla writes, the map returns every column as it
was: the episode's parquet rows, column types and HF features (the `huggingface` schema metadata's `info`) are
the same with or without it. One thing differs: the map leaves `datasets`' fingerprint of its transform in
that metadata, which `datasets` uses only as a cache key for transforms of a loaded dataset; a skipped map
leaves none (and `datasets` makes one when it loads the files).

`replace()` makes LeRobot's writer call `embed_images_if_needed`, which runs LeRobot's function whenever a
feature needs embedding and otherwise returns the dataset unchanged; `restore()` puts LeRobot's function back
(both called only by this room's `install()` / `uninstall()`; `lerobot_embed_images()` is LeRobot's own function).
"""

from __future__ import annotations

import sys
from typing import Any

_lerobot: Any = None  # LeRobot's embed_images, kept when it is first replaced


def needs_embed(feature: Any) -> bool:
    """True when a (possibly nested) HF feature holds anything `embed_table_storage` would embed."""
    if hasattr(feature, "embed_storage"):  # datasets.Image, Audio, Video, Pdf, ...
        return True
    if isinstance(feature, dict):  # datasets.Features, struct
        return any(needs_embed(f) for f in feature.values())
    if isinstance(feature, (list, tuple)):  # the [feature] list shorthand
        return any(needs_embed(f) for f in feature)
    inner = getattr(feature, "feature", None)  # List, LargeList, Sequence
    return inner is not None and needs_embed(inner)


def embed_images_if_needed(dataset: Any) -> Any:
    """LeRobot's `embed_images(dataset)` when a feature needs embedding; otherwise `dataset` itself."""
    return lerobot_embed_images()(dataset) if needs_embed(dataset.features) else dataset


def lerobot_embed_images() -> Any:
    """LeRobot's own `embed_images`, installed or not."""
    if _lerobot is not None:
        return _lerobot
    from lerobot.datasets import dataset_writer

    return dataset_writer.embed_images


def replace() -> None:
    """Make LeRobot's dataset writer skip the embed map on datasets with nothing to embed."""
    global _lerobot
    from lerobot.datasets import dataset_writer

    if _lerobot is None:
        _lerobot = dataset_writer.embed_images
    dataset_writer.embed_images = embed_images_if_needed


def restore() -> None:
    """LeRobot's own `embed_images` where its dataset writer looks it up."""
    from lerobot.datasets import dataset_writer

    dataset_writer.embed_images = lerobot_embed_images()


def replaced() -> bool:
    """Whether LeRobot looks this part up here now (never imports LeRobot)."""
    dataset_writer = sys.modules.get("lerobot.datasets.dataset_writer")  # not imported: nothing replaced
    return dataset_writer is not None and dataset_writer.embed_images is embed_images_if_needed
