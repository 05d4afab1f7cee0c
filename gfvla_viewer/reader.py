"""One episode of a LeRobot v3.0 dataset, read straight from its parquet files.

No `LeRobotDataset` (and so no torch) is needed: the metadata is `meta/info.json` plus
`meta/episodes/*.parquet`, the frames are the episode's rows of its `data/*.parquet` file. Videos stay on disk
(`VideoSpan` says where the episode lies in which MP4); `image` features (PNG bytes in the parquet) are read
lazily, one row group at a time.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from gfvla_data.errors import GfvlaError
from gfvla_dataset import DatasetFiles

LANGUAGE_COLUMNS = ("language_persistent", "language_events")


@dataclass(frozen=True)
class VideoSpan:
    """Where one episode of one camera lies: seconds [from_s, to_s) of `path`."""

    key: str
    path: Path
    from_s: float
    to_s: float
    codec: str  # info.json's video.codec: "av1", "h264", "hevc", ...
    is_depth: bool
    info: dict  # the feature's info dict (depth quantizer parameters live here)


@dataclass(frozen=True)
class DatasetMeta:
    root: Path
    name: str
    fps: int
    features: dict[str, dict]
    episodes: list[dict]  # meta/episodes rows without stats/*
    video_path: str | None  # template from info.json
    data_path: str | None = None  # template from info.json (None: LeRobot v3.0's default)

    @property
    def total_episodes(self) -> int:
        return len(self.episodes)

    def names(self, key: str) -> list[str] | None:
        names = self.features.get(key, {}).get("names")
        if isinstance(names, dict):  # older datasets: {"motors": [...]}
            names = next(iter(names.values()), None)
        return list(names) if isinstance(names, list) else None

    def keys_of(self, *dtypes: str) -> list[str]:
        return [k for k, f in self.features.items() if f.get("dtype") in dtypes]


@dataclass
class Episode:
    meta: DatasetMeta
    index: int
    frame_index: np.ndarray  # (T,) int64
    timestamp: np.ndarray  # (T,) float64 seconds
    vectors: dict[str, np.ndarray]  # numeric features, (T, K)
    strings: dict[str, list[str]]  # string features, T values
    tasks: list[str]  # per frame
    language: list[dict]  # the episode's language_persistent rows (style, content, timestamp, ...)
    videos: dict[str, VideoSpan] = field(default_factory=dict)
    image_keys: list[str] = field(default_factory=list)  # `image` features, read with iter_images
    data_file: Path | None = None

    @property
    def num_frames(self) -> int:
        return int(self.frame_index.shape[0])

    def has_gfvla(self) -> bool:
        return "gf.scene_graph" in self.strings

    def iter_images(self, key: str, batch_rows: int = 64) -> Iterator[bytes]:
        """The encoded (PNG) bytes of an `image` feature, frame by frame, without loading the column at once."""
        pf = pq.ParquetFile(self.data_file)
        for batch in pf.iter_batches(batch_size=batch_rows, columns=["episode_index", key]):
            ep = batch.column(0).to_numpy()
            for value, e in zip(batch.column(1).to_pylist(), ep):
                if e == self.index:
                    yield value["bytes"]


def open_dataset(path: str | Path) -> DatasetMeta:
    root = Path(path)
    if not root.exists():
        raise GfvlaError(f"{root}: no such dataset; pass the folder that holds meta/info.json")
    files = DatasetFiles(root)
    info = files.info()
    version = str(info.get("codebase_version", "?"))
    if not version.startswith("v3."):
        raise GfvlaError(
            f"{root}: a LeRobot {version} dataset, the viewer reads v3.x; convert it with "
            "'python -m lerobot.scripts.convert_dataset_v21_to_v30'"
        )
    if not files.episode_files():
        raise GfvlaError(f"{root}: no meta/episodes/*.parquet; the dataset was not finalized, write it again")
    return DatasetMeta(
        root=root,
        name=root.name,
        fps=int(info["fps"]),
        features=info.get("features", {}),
        episodes=files.episodes(),
        video_path=info.get("video_path"),
        data_path=info.get("data_path"),
    )


def _episode_row(meta: DatasetMeta, index: int) -> dict:
    if not 0 <= index < meta.total_episodes:
        raise GfvlaError(
            f"episode {index}: {meta.root} has {meta.total_episodes} episodes "
            f"(0..{meta.total_episodes - 1}); pick one of those"
        )
    row = meta.episodes[index]
    if row["episode_index"] != index:
        raise GfvlaError(
            f"{meta.root}: meta/episodes has no row for episode {index}; repair the dataset's metadata"
        )
    return row


def _video_spans(meta: DatasetMeta, row: dict) -> dict[str, VideoSpan]:
    spans = {}
    for key in meta.keys_of("video"):
        f = meta.features[key]
        info = f.get("info") or {}
        path = DatasetFiles(meta.root).video_file(
            key,
            row[f"videos/{key}/chunk_index"],
            row[f"videos/{key}/file_index"],
            info={"video_path": meta.video_path},
        )
        if not path.is_file():
            raise GfvlaError(
                f"{path}: video of {key} missing; the dataset is incomplete, download or convert it again"
            )
        spans[key] = VideoSpan(
            key=key,
            path=path,
            from_s=float(row[f"videos/{key}/from_timestamp"]),
            to_s=float(row[f"videos/{key}/to_timestamp"]),
            codec=str(info.get("video.codec", "")),
            is_depth=bool(info.get("is_depth_map") or info.get("video.is_depth_map")),
            info=info,
        )
    return spans


def read_episode(meta: DatasetMeta, index: int) -> Episode:
    row = _episode_row(meta, index)
    chunk, file = row["data/chunk_index"], row["data/file_index"]
    data_file = DatasetFiles(meta.root).data_file(chunk, file, info={"data_path": meta.data_path})
    if not data_file.is_file():
        raise GfvlaError(f"{data_file}: missing; the dataset is incomplete, download or convert it again")
    image_keys = meta.keys_of("image")
    schema = pq.read_schema(data_file)
    columns = [c for c in schema.names if c not in image_keys]
    table = pq.read_table(data_file, columns=columns, filters=[("episode_index", "=", index)])
    table = table.sort_by("frame_index")
    vectors, strings = {}, {}
    for key in table.column_names:
        if key in ("episode_index", "frame_index", "timestamp", "index", "task_index", *LANGUAGE_COLUMNS):
            continue
        col = table.column(key)
        dtype = meta.features.get(key, {}).get("dtype")
        if dtype == "string":
            strings[key] = col.to_pylist()
        elif dtype not in (None, "image", "video", "language"):
            vectors[key] = _numeric(col)
    language = []
    if "language_persistent" in table.column_names and table.num_rows:
        language = list(table.column("language_persistent")[0].as_py() or [])
    tasks = _tasks(meta, table.column("task_index").to_numpy()) if "task_index" in table.column_names else []
    return Episode(
        meta=meta,
        index=index,
        frame_index=table.column("frame_index").to_numpy().astype(np.int64),
        timestamp=table.column("timestamp").to_numpy().astype(np.float64),
        vectors=vectors,
        strings=strings,
        tasks=tasks,
        language=language,
        videos=_video_spans(meta, row),
        image_keys=image_keys,
        data_file=data_file,
    )


def _numeric(col) -> np.ndarray:
    """A (T, K) array of a numeric column: scalars or fixed-size lists (flattened without Python objects)."""
    import pyarrow as pa

    arr = col.combine_chunks()
    n = len(arr)
    while (
        pa.types.is_list(arr.type)
        or pa.types.is_fixed_size_list(arr.type)
        or pa.types.is_large_list(arr.type)
    ):
        arr = arr.flatten()
    return arr.to_numpy(zero_copy_only=False).reshape(n, -1)


def _tasks(meta: DatasetMeta, task_index: np.ndarray) -> list[str]:
    path = meta.root / "meta" / "tasks.parquet"
    if not path.is_file():
        return []
    t = pq.read_table(path)
    # LeRobot writes the task strings as the pandas index ("task" or "__index_level_0__") and task_index as a column.
    name_col = "task" if "task" in t.column_names else next(c for c in t.column_names if c != "task_index")
    by_index = dict(zip(t.column("task_index").to_pylist(), t.column(name_col).to_pylist()))
    return [by_index.get(int(i), "") for i in task_index]
