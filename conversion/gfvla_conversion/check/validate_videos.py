"""Video files against what `meta/info.json` and `meta/episodes` say of them, by decoding.

A file's header frame count is not evidence that the frames are there (a truncated MP4 keeps its header), so:

* the codec of every file must be the feature's `info["video.codec"]` (LeRobot's readers pick the decoder and
  timestamps from it; a file that holds another codec breaks `gfvla view` and training);
* quick (the default): the first and last frame of every episode's span must decode at their timestamps;
* deep (`gfvla validate --deep`): every frame is decoded, and each episode's span must hold exactly its length.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from gfvla_conversion.check.validate_findings import short_error
from gfvla_dataset import EpisodeVideoSpan, spans_by_file, video_features, video_spans


class Reporter(Protocol):
    def error(self, path: str, message: str, key: str | None = None) -> None: ...


def file_codec(path: Path) -> str:
    import av

    with av.open(str(path)) as c:
        return c.streams.video[0].codec.canonical_name


def frames_at(path: Path, times_s: list[float], fps: int) -> list[bool]:
    """Whether a frame decodes within half a frame of each time (seeking to the keyframe before it)."""
    import av

    tol = 0.5 / fps
    found = []
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        tb = float(s.time_base)
        for t in times_s:
            ok = False
            try:
                c.seek(max(0, int((t - tol) / tb)), stream=s, backward=True, any_frame=False)
                for frame in c.decode(s):
                    ft = frame.pts * tb if frame.pts is not None else None
                    if ft is None:
                        continue
                    if ft >= t - tol:
                        ok = abs(ft - t) <= tol
                        break
            except (av.error.FFmpegError, OSError, ValueError):
                ok = False
            found.append(ok)
    return found


def all_frame_times(path: Path) -> np.ndarray:
    """Timestamps (s) of every frame that decodes, in order; stops at the first undecodable packet."""
    import av

    times = []
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        tb = float(s.time_base)
        try:
            for frame in c.decode(s):
                if frame.pts is not None:
                    times.append(frame.pts * tb)
        except (av.error.FFmpegError, OSError, ValueError):
            pass
    return np.asarray(times, dtype=np.float64)


def check_file(
    rel: str,
    path: Path,
    key: str,
    declared_codec: str | None,
    spans: list[EpisodeVideoSpan],
    fps: int,
    rep: Reporter,
    deep: bool,
) -> None:
    """Codec and decodable frames of one video file holding the given episode spans."""
    try:
        codec = file_codec(path)
    except Exception as exc:  # noqa: BLE001 -- any container error is one finding
        rep.error(rel, f"cannot be opened ({short_error(exc)}); the video is damaged, reconvert the dataset")
        return
    if declared_codec and codec != declared_codec:
        rep.error(
            rel,
            f"holds {codec} video but meta/info.json declares video.codec {declared_codec!r} for {key!r}; "
            f"re-encode the file to {declared_codec} or set the feature's video.codec to {codec!r}",
        )
    if deep:
        times = all_frame_times(path)
        for sp in spans:
            n = int(np.count_nonzero((times >= sp.start_s - 0.5 / fps) & (times < sp.end_s - 0.5 / fps)))
            if n != sp.length:
                rep.error(
                    rel,
                    f"episode {sp.episode}: {n} of its {sp.length} frames decode in {key}'s span "
                    f"{sp.start_s:.3f}-{sp.end_s:.3f} s; the video is truncated or damaged, reconvert",
                    key=f"deep:{key}",
                )
        return
    targets: list[tuple[EpisodeVideoSpan, str, float]] = []
    for sp in spans:
        targets.append((sp, "first", sp.start_s))
        targets.append((sp, "last", sp.start_s + (sp.length - 1) / fps))
    try:
        ok = frames_at(path, [t for _, _, t in targets], fps)
    except Exception as exc:  # noqa: BLE001
        rep.error(rel, f"cannot be decoded ({short_error(exc)}); the video is damaged, reconvert the dataset")
        return
    for (sp, which, t), good in zip(targets, ok):
        if not good:
            rep.error(
                rel,
                f"episode {sp.episode}: its {which} frame (t={t:.3f} s) of {key} does not decode; the "
                "video is truncated or damaged (gfvla validate --deep decodes every frame), reconvert",
                key=f"decode:{key}",
            )


def check_decoding(root: Path, info: dict, eps: dict, rep: Reporter, deep: bool = False) -> None:
    """`check_file` for every video file of every video feature that meta/episodes refers to."""
    fps = info["fps"]
    for key, ft in video_features(info).items():
        spans = video_spans(info, eps, key)
        if spans is None:
            continue  # reported by the span checks
        declared = (ft.get("info") or {}).get("video.codec")
        for rel, file_spans in sorted(spans_by_file(spans).items()):
            path = root / rel
            if path.exists():
                check_file(rel, path, key, declared, file_spans, fps, rep, deep)
