"""One time base for datasets and the env: a dataset at the control rate, analysed at the source rate.

The block world (and a robot driven the same way) steps at its control rate: one observation, one command, 5
Hz. A dataset for training a policy should have one frame per control step, so that a policy's chunk, its
temporal ensembling and `lerobot-eval`'s one `select_action` per env step all count the same steps. Converting
with `--fps 5` (topic map `dataset_fps: 5`) gives exactly that: frame k is the k-th command instant (the
grid's phase is the first command's stamp), its images and state are sampled at that instant and its action is
the command issued then.

The engine's information measures need the source rate, though: its 1 s window holds 30 samples at 30 Hz but
only 5 at 5 Hz, too few for an entropy or an MI. So the readers keep the tracks on the source grid (the topic
map's `fps`, a multiple of the dataset's), the engine analyses them there, and `to_dataset_frames` samples its
results at the dataset's frames: every `stride`-th source frame, each with the windows computed from all
source samples. Segments' frame ranges map to the first dataset frame at or after their source frames.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from gfvla_conversion.common.episode import SourceEpisode
from gfvla_conversion.common.errors import ConversionError


@dataclass(frozen=True)
class TimeBase:
    """How a dataset's frames relate to the source (kept in each episode's provenance metadata)."""

    dataset_fps: float
    analysis_fps: float  # the rate the engine's windows ran at
    frames_at: str  # "commands": frame k = the k-th command instant
    anchor_topic: str  # the stream whose first sample sets the frames' phase
    action_lead_s: float  # a command stamped up to this long after a frame instant is that frame's command

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def is_whole_fps(fps: float) -> bool:
    """Whether `fps` is a frame rate a LeRobot dataset can have: a positive whole number. Every check of a
    rate (an option, a topic map, a source, the writer's spec) asks here."""
    return fps > 0 and fps == round(fps)


@dataclass(frozen=True)
class RunTimeBase:
    """A conversion run's one time base: worked out once while planning (`trials_time_base`,
    `demos_time_base`), carried in the run spec, and read by every reader of the run.

    trials: `dataset_fps` is --fps, else the topic map's `dataset_fps`, else its `fps`; `source_fps` is the
    map's grid (the engine's rate), a whole multiple of it. demos: `dataset_fps` is --fps, or None for each
    demo at its own video rate; `source_fps` is None (each demo's video rate, checked against `dataset_fps`
    per demo)."""

    dataset_fps: int | None
    source_fps: float | None = None

    @property
    def stride(self) -> int:
        """Source-grid frames per dataset frame (trials; 1 where the dataset is the source grid)."""
        if self.dataset_fps is None or self.source_fps is None:
            return 1
        return int(round(self.source_fps / self.dataset_fps))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> RunTimeBase:
        return cls(**d)


def trials_time_base(topic_map, fps: float | None, where: str) -> RunTimeBase:
    """The time base of trials read through `topic_map` (a `TopicMap`) with --fps `fps` (None: the map's)."""
    dataset_fps = fps if fps is not None else topic_map.dataset_fps or topic_map.fps
    stride_for(topic_map.fps, dataset_fps, where)
    return RunTimeBase(dataset_fps=int(round(dataset_fps)), source_fps=float(topic_map.fps))


def demos_time_base(fps: float | None) -> RunTimeBase:
    """The time base of demonstrations converted with --fps `fps` (None: each at its video's rate)."""
    if fps is not None and not is_whole_fps(fps):
        raise ConversionError(_not_whole(fps, "convert demos"))
    return RunTimeBase(dataset_fps=None if fps is None else int(fps))


def _not_whole(fps: float, where: str) -> str:
    return f"{where}: --fps {fps:g}: the dataset's fps must be a positive whole number"


def stride_for(source_fps: float, dataset_fps: float, where: str) -> int:
    """Source frames per dataset frame; one line naming the rates when they do not divide."""
    if not is_whole_fps(dataset_fps):
        raise ConversionError(_not_whole(dataset_fps, where))
    stride = source_fps / dataset_fps
    if dataset_fps > source_fps or not math.isclose(stride, round(stride)):
        raise ConversionError(
            f"{where}: --fps {dataset_fps:g} does not divide the source grid's {source_fps:g} fps; "
            f"use a divisor of {source_fps:g} (5 is the block world's control rate) or change "
            "fps in the topic map"
        )
    return int(round(stride))


def _take(obj, frames: np.ndarray, count: int, **changes):
    """A copy of a dataclass with every per-frame array (first axis = `count`) sampled at `frames`."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == count and f.name not in changes:
            changes[f.name] = v[frames]
    return dataclasses.replace(obj, **changes)


def _to_frame(source_frame: int, stride: int, n_out: int) -> int:
    return min(-(-int(source_frame) // stride), n_out)


def _segmentation(seg, stride: int, n_out: int, fps: float):
    prims = [
        dataclasses.replace(
            p,
            start_frame=_to_frame(p.start_frame, stride, n_out),
            end_frame=_to_frame(p.end_frame, stride, n_out),
        )
        for p in seg.primitives
    ]
    subs = [
        dataclasses.replace(
            s,
            start_frame=_to_frame(s.start_frame, stride, n_out),
            end_frame=_to_frame(s.end_frame, stride, n_out),
        )
        for s in seg.subtasks
    ]
    return dataclasses.replace(seg, fps=fps, num_frames=n_out, primitives=prims, subtasks=subs)


def to_dataset_frames(episode: SourceEpisode, analysis):
    """(episode, analysis) on the dataset's frames: unchanged when the episode has no `analysis_frames`."""
    frames = episode.analysis_frames
    if frames is None:
        return episode, analysis
    tr = episode.tracks
    n_src, n_out = tr.num_frames, len(frames)
    if n_out != episode.num_frames or (n_out and (frames[0] != 0 or int(frames[-1]) >= n_src)):
        raise ConversionError(
            f"{episode.source}: {n_out} dataset frames do not map into the {n_src} source frames; "
            "the reader must give analysis_frames for every dataset frame"
        )
    steps = np.diff(frames)
    stride = int(steps[0]) if len(steps) else 1
    if len(steps) and not np.all(steps == stride):
        raise ConversionError(f"{episode.source}: dataset frames are not evenly spaced on the source grid")
    fps = float(episode.fps)
    stamps = np.arange(n_out, dtype=np.float64) / fps
    tracks = _take(tr, frames, n_src, frame_index=np.arange(n_out, dtype=np.int64), timestamp=stamps, fps=fps)
    features = _take(analysis.features, frames, n_src, fps=fps)
    labels = _take(analysis.labels, frames, n_src)
    graphs = [
        dataclasses.replace(analysis.graphs[j], frame_index=k, timestamp=float(stamps[k]))
        for k, j in enumerate(frames.tolist())
    ]
    seg = _segmentation(analysis.segmentation, stride, n_out, fps)
    out_analysis = dataclasses.replace(
        analysis, tracks=tracks, features=features, labels=labels, graphs=graphs, segmentation=seg
    )
    return dataclasses.replace(episode, tracks=tracks, analysis_frames=None), out_analysis


class StridedFrames:
    """Every `stride`-th frame of a camera stream (lazy, like the stream itself)."""

    def __init__(self, source, stride: int):
        self.source, self.stride = source, stride
        self.height, self.width = source.height, source.width

    def __len__(self) -> int:
        return -(-len(self.source) // self.stride)

    def __iter__(self):
        for i, frame in enumerate(self.source):
            if i % self.stride == 0:
                yield frame


def demo_at_rate(episode: SourceEpisode, dataset_fps: float) -> SourceEpisode:
    """A demonstration read at its video rate, put on a `dataset_fps` grid: frames every stride-th video
    frame, state sampled there, action = the hand pose at the next dataset frame (0.2 s ahead at 5 fps, as the
    env's command is the target it reaches by the next step), tracks kept at the video rate for the engine."""
    stride = stride_for(episode.fps, dataset_fps, str(episode.source))
    if stride == 1:
        return episode
    idx = np.arange(0, episode.num_frames, stride, dtype=np.int64)
    state = episode.state[idx]
    action = np.concatenate([state[1:], state[-1:]], axis=0)
    meta = dict(
        episode.metadata,
        time_base=TimeBase(
            dataset_fps=float(dataset_fps),
            analysis_fps=float(episode.fps),
            frames_at="video_frames",
            anchor_topic="",
            action_lead_s=0.0,
        ).to_dict(),
    )
    if "hand_valid" in meta:
        meta["hand_valid"] = np.asarray(meta["hand_valid"])[idx]
    return dataclasses.replace(
        episode,
        fps=float(dataset_fps),
        timestamps=np.arange(len(idx), dtype=np.float64) / dataset_fps,
        state=state,
        action=action.astype(np.float32),
        cameras={k: StridedFrames(v, stride) for k, v in episode.cameras.items()},
        depth={k: StridedFrames(v, stride) for k, v in episode.depth.items()},
        metadata=meta,
        analysis_frames=idx,
    )
