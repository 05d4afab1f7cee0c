"""Where things are in a LeRobot v3.0 dataset folder, and reading them."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from gfvla_data.errors import GfvlaError
from gfvla_data.fileio import read_document

DEFAULT_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"  # LeRobot v3.0's template


@dataclass(frozen=True)
class DatasetFiles:
    """The files of the dataset at `root` (nothing is read until asked)."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def info_path(self) -> Path:
        return self.root / "meta" / "info.json"

    def info(self) -> dict:
        """meta/info.json; a missing or unreadable one is a GfvlaError naming it."""
        if not self.info_path.is_file():
            raise GfvlaError(
                f"{self.root}: not a LeRobot dataset (no meta/info.json); pass a dataset root folder"
            )
        return read_document(self.info_path, "json")

    def features(self) -> dict:
        return self.info().get("features", {})

    def data_files(self) -> list[Path]:
        """Every data parquet file, in path order (the order LeRobot's loader reads them in)."""
        return sorted((self.root / "data").rglob("*.parquet"))

    def episode_files(self) -> list[Path]:
        """Every meta/episodes parquet file, in path order."""
        return sorted((self.root / "meta" / "episodes").rglob("*.parquet"))

    def episodes(self, with_stats: bool = False) -> list[dict]:
        """The meta/episodes rows sorted by episode_index (without the stats/* columns unless `with_stats`)."""
        import pyarrow.parquet as pq

        rows: list[dict] = []
        for f in self.episode_files():
            cols = [c for c in pq.read_schema(f).names if with_stats or not c.startswith("stats/")]
            rows += pq.read_table(f, columns=cols).to_pylist()
        rows.sort(key=lambda e: e["episode_index"])
        return rows

    def tables(self, columns: list[str] | None = None) -> Iterator[tuple[Path, object]]:
        """(file, pyarrow table of `columns`, default all) for every data file, in path order."""
        import pyarrow.parquet as pq

        for f in self.data_files():
            yield f, pq.read_table(f, columns=columns)

    def data_file(self, chunk: int, file: int, info: dict | None = None) -> Path:
        """The data file holding chunk `chunk`, file `file` (info.json's data_path template)."""
        template = (info if info is not None else self.info()).get("data_path") or DEFAULT_DATA_PATH
        return self.root / template.format(chunk_index=chunk, file_index=file)

    def video_file(self, key: str, chunk: int, file: int, info: dict | None = None) -> Path:
        """The MP4 of video feature `key` in chunk `chunk`, file `file` (info.json's video_path template)."""
        template = (info if info is not None else self.info()).get("video_path")
        if not template:
            raise GfvlaError(
                f"{self.info_path}: no video_path, yet feature {key!r} is a video; repair the metadata"
            )
        return self.root / template.format(video_key=key, chunk_index=chunk, file_index=file)
