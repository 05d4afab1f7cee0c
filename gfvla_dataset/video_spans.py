"""Where each episode's frames lie in a video feature's MP4 files, from the meta/episodes table."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

SPAN_COLUMNS = ("chunk_index", "file_index", "from_timestamp", "to_timestamp")


@dataclass(frozen=True)
class EpisodeVideoSpan:
    """One episode's span in one MP4 of one video feature."""

    file: str  # the MP4, relative to the dataset root (info.json's video_path template)
    episode: int
    start_s: float
    end_s: float  # exclusive
    length: int  # the episode's frames (meta/episodes `length`)


def video_features(info: dict) -> dict[str, dict]:
    """The video features of info.json (key -> feature), in its order."""
    return {key: ft for key, ft in info["features"].items() if ft.get("dtype") == "video"}


def video_spans(info: dict, episodes: Mapping[str, Sequence], key: str) -> list[EpisodeVideoSpan] | None:
    """The spans of video feature `key`, one per row of `episodes` (meta/episodes as columns) in row order;
    None when the table lacks one of the feature's `videos/<key>/...` columns."""
    cols = [f"videos/{key}/{c}" for c in SPAN_COLUMNS]
    if any(c not in episodes for c in cols):
        return None
    chunk, file, t0, t1 = (episodes[c] for c in cols)
    template = info["video_path"]
    return [
        EpisodeVideoSpan(
            template.format(video_key=key, chunk_index=int(chunk[i]), file_index=int(file[i])),
            int(episodes["episode_index"][i]),
            float(t0[i]),
            float(t1[i]),
            int(episodes["length"][i]),
        )
        for i in range(len(chunk))
    ]


def spans_by_file(spans: list[EpisodeVideoSpan]) -> dict[str, list[EpisodeVideoSpan]]:
    """The spans grouped by their MP4, in the order the files first appear."""
    out: dict[str, list[EpisodeVideoSpan]] = defaultdict(list)
    for sp in spans:
        out[sp.file].append(sp)
    return dict(out)
