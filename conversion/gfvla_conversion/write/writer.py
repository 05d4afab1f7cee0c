"""Write `SourceEpisode`s plus their engine `Analysis` into an enriched LeRobot v3.0 dataset (`gfvla.dataset/1`).

    with EnrichedDatasetWriter(out, spec, engine_config=cfg) as w:
        for episode in episodes:
            w.add_episode(episode, analyze(episode.tracks, cfg))
    # on leaving the block: finalize, string and language columns, episode columns, rename <out>.partial -> <out>

Frames go through `LeRobotDataset.create / add_frame / save_episode / finalize` with what was recorded (state,
action, task, cameras). The engine's columns do not: LeRobot's `add_frame` checks and buffers every column of every
frame, and its per-episode `embed_images` map pays per column on every row (over all of gfvla's columns 3.4x
what it pays over the recorded ones: `benchmarks/bench_embed_map.py`). The writer keeps them per episode, the
gfvla string columns (`schema.GF_STRING_COLUMNS`: scene graph, plan, segments, provenance) and the numeric ones
(`schema.ENGINE_NUMERIC_COLUMNS`, with their statistics computed by LeRobot's own `compute_episode_stats`), and
writes them after `finalize` in the one rewrite of each data file that adds the language columns
(`dataset_meta.write_frame_columns`, `write_episode_stats`), declared in info.json as `schema.build_features` gives
them, so the finished dataset is the one LeRobot writes with every column through `add_frame`
(`tests/conversion/test_dataset_columns_after_finalize.py` compares the two). The dataset is built in
`<out>.partial` and renamed at the end, so `<out>` either does not exist or is complete. An error inside the block
removes the partial directory.
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gfvla_conversion.common import schema as S
from gfvla_conversion.common.environment_errors import classify as classify_environment
from gfvla_conversion.common.episode import SourceEpisode
from gfvla_conversion.lerobot_changes.streaming_encoder import (
    check_no_drops,
    streaming_encoder,
    wait_for_encoders,
)
from gfvla_conversion.readers.timebase import is_whole_fps
from gfvla_conversion.write.dataset_meta import (
    EpisodeStrings,
    episode_columns,
    write_episode_columns,
    write_episode_stats,
    write_frame_columns,
)
from gfvla_conversion.write.encoding import EncodingOptions, depth_encoder, rgb_encoder
from gfvla_conversion.write.episode_rows import (
    AnalysisLike,
    episode_constants,
    graph_columns,
    language_rows,
    plan_dict,
    recorded_rows,
)
from gfvla_data.errors import GfvlaError

log = logging.getLogger(__name__)


@dataclass
class EpisodeSummary:
    episode_index: int
    source: str
    frames: int
    subtasks: int
    primitives: int


@contextmanager
def _no_datasets_progress_bar() -> Iterator[None]:
    """Inside: no `datasets` progress bar. LeRobot's save_episode runs a `datasets` map (embed_images) that
    draws one per episode; gfvla shows its own progress. Leaves the setting alone where the user's
    HF_DATASETS_DISABLE_PROGRESS_BARS decides it, or where the bars are off already."""
    import datasets

    if (
        datasets.config.HF_DATASETS_DISABLE_PROGRESS_BARS is not None
        or not datasets.is_progress_bar_enabled()
    ):
        yield
        return
    datasets.disable_progress_bars()
    try:
        yield
    finally:
        datasets.enable_progress_bars()


AFTER_FINALIZE = frozenset(S.GF_STRING_COLUMNS) | frozenset(S.ENGINE_NUMERIC_COLUMNS)


def lerobot_features(features: dict[str, dict]) -> dict[str, dict]:
    """The features handed to `LeRobotDataset.create`: all but the engine's columns, written after `finalize`."""
    return {k: v for k, v in features.items() if k not in AFTER_FINALIZE}


def _remove_empty_dirs(top: Path) -> None:
    if top.is_dir() and not any(p.is_file() for p in top.rglob("*")):
        shutil.rmtree(top)


class EnrichedDatasetWriter:
    """Builds an enriched dataset (`gfvla.dataset/1`) in `<out>.partial` episode by episode through a
    `LeRobotDataset` (whose own `DatasetWriter` writes the files); `close()` finishes it and renames it to `<out>`.

    `encoder_threads` goes to `LeRobotDataset.create(encoder_threads=...)`: threads per video encoder (None
    lets the codec choose; 1 per worker when several workers share the machine).

    The engine's columns stay out of LeRobot's per-frame path (held here per episode, written by `close()`).
    The writer changes nothing of LeRobot's: a conversion run makes its parts faster around it
    (`gfvla_conversion.lerobot_changes.installed()`), with the same dataset either way."""

    def __init__(
        self,
        out: str | Path,
        spec: S.DatasetSpec,
        *,
        repo_id: str | None = None,
        engine_config: Any = None,
        image_writer_threads: int = 0,
        parallel_encoding: bool = False,
        encoder_threads: int | None = None,
        encoding: EncodingOptions | None = None,
    ):
        from lerobot.datasets import LeRobotDataset

        self.out = Path(out)
        self.partial = self.out.with_name(self.out.name + ".partial")
        if self.out.exists():
            raise GfvlaError(f"{self.out}: already exists; choose a new output directory or remove it")
        if self.partial.exists():
            raise GfvlaError(f"{self.partial}: left by an interrupted run; remove it and convert again")
        if not is_whole_fps(spec.fps):
            raise GfvlaError(f"fps {spec.fps}: LeRobot needs a positive whole number; resample the sources")
        self.spec = spec
        self.engine_config = engine_config
        self.features = S.build_features(spec)  # what the finished dataset declares
        self.partial.parent.mkdir(parents=True, exist_ok=True)
        self.encoding = encoding or EncodingOptions()
        self._ds = LeRobotDataset.create(
            repo_id or f"local/{self.out.name}",
            fps=int(spec.fps),
            features=lerobot_features(self.features),
            root=self.partial,
            robot_type=spec.robot_type,
            use_videos=spec.use_videos,
            video_backend="pyav",
            rgb_encoder=rgb_encoder(spec.vcodec) if spec.use_videos else None,
            depth_encoder=depth_encoder(
                self.encoding.depth_preset,
                ctu=self.encoding.depth_ctu,
                gop=self.encoding.depth_gop,
                rd=self.encoding.depth_rd,
            )
            if spec.use_videos
            else None,
            image_writer_threads=image_writer_threads,
            encoder_threads=encoder_threads,
            streaming_encoding=self.encoding.streaming and spec.use_videos,
            encoder_queue_maxsize=self.encoding.queue_frames,
        )
        self._language: dict[int, list[dict]] = {}
        self._strings: dict[int, EpisodeStrings] = {}
        self._numeric: dict[int, dict] = {}
        self._engine_stats: dict[int, dict] = {}
        self._episode_columns: dict[int, dict] = {}
        self.summaries: list[EpisodeSummary] = []
        # LeRobot forks one encoder process per camera; forking a threaded process can deadlock, so the
        # default encodes cameras one after another (an AV1 encoder hang was seen once with several encoders at once).
        self._parallel_encoding = parallel_encoding
        self._closed = False
        try:
            streaming_encoder(
                self._ds
            )  # before any frame: a LeRobot whose encoder the no-drop wait cannot read
        except BaseException:
            self.abort()
            raise

    def add_episode(self, episode: SourceEpisode, analysis: AnalysisLike) -> EpisodeSummary:
        """Write one episode. On a GfvlaError nothing of it is kept and the writer stays usable (skip and go on)."""
        from lerobot.datasets.compute_stats import compute_episode_stats

        constants = episode_constants(
            episode, analysis, self.spec, getattr(analysis, "config", self.engine_config)
        )
        rows = recorded_rows(episode, analysis, self.spec)
        engine = graph_columns(episode.source, episode.tracks, analysis, self.spec)
        # what LeRobot's save_episode would compute from these columns' stacked frames
        engine_stats = compute_episode_stats(engine.numeric, self.features)
        index = self._ds.meta.total_episodes
        strings = EpisodeStrings(
            per_frame={S.GF_SCENE_GRAPH: engine.scene_graphs},
            constant={k: constants[k] for k in S.GF_EPISODE_CONSTANT},
        )
        try:
            for row in rows:
                wait_for_encoders(self._ds)  # the streaming encoder drops a frame that finds its queue full
                self._ds.add_frame(row)
            with _no_datasets_progress_bar():
                self._ds.save_episode(parallel_encoding=self._parallel_encoding)
            check_no_drops(self._ds, str(episode.source))
        except BaseException as exc:
            # Before the episode's files go (that frees space): a full or read-only disk is the machine's
            # failure, not this source's, even where LeRobot hid the OSError (a swallowed PNG write, a wrapped
            # encoder error).
            env = classify_environment(exc, self.partial) if isinstance(exc, Exception) else None
            self._ds.clear_episode_buffer()
            if env is not None:
                raise env from exc
            raise
        self._strings[index] = strings
        self._numeric[index] = engine.numeric
        self._engine_stats[index] = engine_stats
        self._language[index] = language_rows(analysis, self.spec.fps, plan_dict(analysis))
        self._episode_columns[index] = episode_columns(
            constants[S.GF_PLAN], constants[S.GF_SEGMENTS], constants[S.GF_PROVENANCE]
        )
        summary = EpisodeSummary(
            index,
            str(episode.source),
            episode.num_frames,
            len(analysis.segmentation.subtasks),
            len(analysis.segmentation.primitives),
        )
        self.summaries.append(summary)
        return summary

    def close(self) -> Path:
        """Finalize, add the engine's and the language columns, their statistics and the episode columns, move
        the dataset into place."""
        if self._closed:
            return self.out
        self._closed = True
        try:
            self._ds.finalize()
            if not self.summaries:
                raise GfvlaError(
                    f"{self.out}: no episode was written; nothing to finalize (check the sources)"
                )
            write_frame_columns(self.partial, self._language, self._strings, self.features, self._numeric)
            write_episode_stats(self.partial, self._engine_stats)
            write_episode_columns(self.partial, self._episode_columns)
            _remove_empty_dirs(self.partial / "images")  # LeRobot's emptied PNG staging folders
        except BaseException:
            self._remove_partial()
            raise
        self.partial.rename(self.out)
        return self.out

    def abort(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._ds.finalize()  # stops encoder/writer threads before the files go
        except Exception as exc:  # the directory is being thrown away; only log
            log.debug("finalize during abort failed: %s", exc)
        self._remove_partial()

    def _remove_partial(self) -> None:
        shutil.rmtree(self.partial, ignore_errors=True)

    def __enter__(self) -> EnrichedDatasetWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
