"""Lazy camera streams of a demonstration folder: RGB from an MP4 (PyAV) or an image folder, depth from 16-bit PNGs.

Each object opens its file(s) only while iterated and yields one frame at a time (a background thread decodes a
few frames ahead: `prefetch.read_ahead`). Problems the user can fix (truncated or unreadable video, wrong frame
count, bad depth PNG) raise a one-line `GfvlaError` naming the file.

A demo's streams are read twice, by perception and then by the dataset writer; decoding them costs as much as the
ArUco detection. `KeptFrames` keeps the frames of perception's pass and hands the same frames to the writer, so
each frame is decoded once, within `FRAME_BUDGET` (decoded frames held at once by the whole process; at 640x480
RGB-D two cameras take 1.5 MB a frame, 46 MB a second of video). A stream that does not fit is decoded again, as
before: what is written is the same either way.
"""

from __future__ import annotations

import threading
import weakref
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from gfvla_conversion.errors import exception_line
from gfvla_conversion.prefetch import read_ahead
from gfvla_data.errors import GfvlaError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


@dataclass
class VideoFrames:
    """RGB frames of a video file, decoded on iteration; `expected` frames are required (fewer = truncated)."""

    path: Path
    height: int
    width: int
    expected: int

    @classmethod
    def open(cls, path: str | Path, expected: int | None = None) -> "VideoFrames":
        import av

        path = Path(path)
        try:
            with av.open(str(path)) as container:
                if not container.streams.video:
                    raise GfvlaError(f"{path}: holds no video stream; re-encode it as H.264 MP4")
                stream = container.streams.video[0]
                width, height = stream.codec_context.width, stream.codec_context.height
                counted = int(stream.frames or 0)
        except GfvlaError:
            raise
        except Exception as exc:  # PyAV raises InvalidDataError, FileNotFoundError, ... for broken files
            raise GfvlaError(f"{path}: cannot be opened as a video ({exception_line(exc)}); re-encode or re-record it") from None
        if expected is None:
            expected = counted if counted > 0 else sum(1 for _ in cls(path, height, width, 0)._decode())
        if counted > 0 and counted < expected:
            raise GfvlaError(f"{path}: has {counted} frames but meta.json says num_frames={expected}; "
                             "the video is truncated: re-record or fix num_frames")
        return cls(path, height, width, expected)

    def __len__(self) -> int:
        return self.expected

    def _decode(self) -> Iterator[np.ndarray]:
        import av

        try:
            with av.open(str(self.path)) as container:
                stream = container.streams.video[0]
                stream.thread_type = "AUTO"
                for frame in container.decode(stream):
                    yield frame.to_ndarray(format="rgb24")
        except Exception as exc:
            raise GfvlaError(f"{self.path}: decoding failed ({exception_line(exc)}); the video is damaged: "
                             "re-encode or re-record it") from None

    def __iter__(self) -> Iterator[np.ndarray]:
        n = 0
        for frame in read_ahead(self._decode()):
            if n == self.expected:
                return  # extra trailing frames (encoder padding) are not part of the episode
            yield frame
            n += 1
        if n < self.expected:
            raise GfvlaError(f"{self.path}: decoded only {n} of {self.expected} frames; the video is truncated: "
                             "re-record it or fix num_frames in meta.json")


def _sorted_images(folder: Path, suffixes: tuple[str, ...]) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in suffixes)


@dataclass
class ImageFolderFrames:
    """RGB frames stored as one image per frame (sorted by name)."""

    files: list[Path]
    height: int
    width: int

    @classmethod
    def open(cls, folder: str | Path, expected: int | None = None) -> "ImageFolderFrames":
        folder = Path(folder)
        files = _sorted_images(folder, IMAGE_SUFFIXES)
        if not files:
            raise GfvlaError(f"{folder}: no .png/.jpg frames; put one image per frame there or provide rgb.mp4")
        if expected is not None and len(files) != expected:
            raise GfvlaError(f"{folder}: has {len(files)} frames but meta.json says num_frames={expected}; "
                             "add the missing frames or fix num_frames")
        first = _read_rgb(files[0])
        return cls(files, int(first.shape[0]), int(first.shape[1]))

    def __len__(self) -> int:
        return len(self.files)

    def __iter__(self) -> Iterator[np.ndarray]:
        for f, img in read_ahead((f, _read_rgb(f)) for f in self.files):
            if img.shape[:2] != (self.height, self.width):
                raise GfvlaError(f"{f}: is {img.shape[1]}x{img.shape[0]}, other frames are {self.width}x{self.height}; "
                                 "all frames of a camera need one size")
            yield img


def _read_rgb(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise GfvlaError(f"{path}: cannot be read as an image; replace the file")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


@dataclass
class DepthFrames:
    """Depth frames, one 16-bit PNG per frame: HxW uint16 in the calibration's depth unit (mm), 0 = no depth."""

    files: list[Path]
    height: int
    width: int

    @classmethod
    def open(cls, folder: str | Path, expected: int) -> "DepthFrames":
        folder = Path(folder)
        files = _sorted_images(folder, (".png",))
        if len(files) != expected:
            raise GfvlaError(f"{folder}: has {len(files)} depth frames but the video has {expected}; "
                             "write one depth PNG per RGB frame (or remove the depth folder)")
        first = _read_depth(files[0])
        return cls(files, int(first.shape[0]), int(first.shape[1]))

    def __len__(self) -> int:
        return len(self.files)

    def __iter__(self) -> Iterator[np.ndarray]:
        return read_ahead(_read_depth(f) for f in self.files)


def _read_depth(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise GfvlaError(f"{path}: cannot be read as a PNG; replace the file")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise GfvlaError(f"{path}: depth must be a single-channel 16-bit PNG in millimetres, got {img.dtype} "
                         f"with {1 if img.ndim == 2 else img.shape[2]} channel(s); re-export it")
    return img


class FrameBudget:
    """Bytes of decoded frames that `KeptFrames` may hold at once, shared by every stream of the process; a
    reservation is also refused when it would take more than half of the memory the system reports available."""

    def __init__(self, limit_bytes: int) -> None:
        self.limit = limit_bytes
        self.used = 0
        self._lock = threading.Lock()

    def reserve(self, nbytes: int) -> bool:
        with self._lock:
            if self.used + nbytes > self.limit:
                return False
            available = available_memory()
            if available is not None and nbytes > available // 2:
                return False
            self.used += nbytes
            return True

    def release(self, nbytes: int) -> None:
        with self._lock:
            self.used -= nbytes


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes; None where the system does not report it."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


FRAME_BUDGET = FrameBudget(2 << 30)  # 2 GiB: a 10 s two-camera RGB-D demo at 640x480 takes 0.9 GiB


class _Reservation:
    """The bytes one stream holds of a budget; whatever is left is given back when the stream is dropped."""

    def __init__(self, budget: FrameBudget, nbytes: int) -> None:
        self.budget, self.nbytes = budget, nbytes

    def give_back(self, nbytes: int | None = None) -> None:
        n = self.nbytes if nbytes is None else min(nbytes, self.nbytes)
        self.nbytes -= n
        self.budget.release(n)


class KeptFrames:
    """A camera stream (`FrameSource`) whose frames, decoded by the first complete pass over it (perception's), are
    kept and yielded again by the first pass after `end_perception()` (the writer's), then released frame by frame.

    Before `end_perception()` a pass gets read-only views, so perception cannot change what the writer receives;
    further perception passes (joined back-ends) replay the kept frames too. A pass stopped early keeps nothing.
    When the budget has no room for the whole stream (`frame_bytes` x frames) nothing is kept and every pass
    decodes, as the plain stream does."""

    def __init__(self, source, frame_bytes: int, budget: FrameBudget = FRAME_BUDGET) -> None:
        self.source = source
        self.height, self.width = source.height, source.width
        self.frame_bytes = frame_bytes
        self.budget = budget
        self._kept: deque[np.ndarray] | None = None  # complete once len == len(source)
        self._reservation: _Reservation | None = None
        self._tried = False  # a pass has tried to keep the frames (once only)
        self._perceiving = True

    def __len__(self) -> int:
        return len(self.source)

    @property
    def kept(self) -> bool:
        """Whether the frames are held, complete, for a replay."""
        return self._kept is not None and len(self._kept) == len(self.source)

    def end_perception(self) -> None:
        """Perception is done: the next pass replays the kept frames (if complete) and releases them."""
        self._perceiving = False
        if not self.kept:
            self._drop()

    def keep_now(self) -> bool:
        """Decode the whole stream now, in the calling thread, and keep it for the writer's pass (as a perception
        pass followed by `end_perception()` does). Decodes nothing and returns False when the budget has no room
        (the writer's pass then decodes, as the plain stream does). Raises what decoding raises."""
        if self._tried or not self._reserve():
            self.end_perception()
            return False
        self._tried = True
        try:
            self._kept.extend(self.source)
        finally:
            self.end_perception()  # drops the frames unless they are complete
        return self.kept

    def __iter__(self) -> Iterator[np.ndarray]:
        if self.kept:
            return self._replay() if self._perceiving else self._hand_over()
        if self._perceiving and not self._tried:
            self._tried = True
            return self._keep()
        return iter(self.source)

    def _reserve(self) -> bool:
        """Reserve the whole stream's bytes and start an empty store for its frames; False when there is no room."""
        nbytes = self.frame_bytes * len(self.source)
        if not self.budget.reserve(nbytes):
            return False
        reservation = _Reservation(self.budget, nbytes)
        weakref.finalize(self, reservation.give_back)  # a stream dropped unread (a skipped source) gives it back
        self._reservation, self._kept = reservation, deque()
        return True

    def _keep(self) -> Iterator[np.ndarray]:
        if not self._reserve():
            yield from self.source
            return
        try:
            for frame in self.source:
                self._kept.append(frame)
                view = frame.view()
                view.flags.writeable = False
                yield view
        finally:
            if not self.kept:
                self._drop()

    def _replay(self) -> Iterator[np.ndarray]:
        for frame in list(self._kept or ()):
            view = frame.view()
            view.flags.writeable = False
            yield view

    def _hand_over(self) -> Iterator[np.ndarray]:
        frames, reservation = self._kept, self._reservation
        self._kept, self._reservation = None, None
        try:
            while frames:
                frame = frames.popleft()
                reservation.give_back(self.frame_bytes)
                yield frame
        finally:
            frames.clear()
            reservation.give_back()

    def _drop(self) -> None:
        self._kept = None
        if self._reservation is not None:
            self._reservation.give_back()
            self._reservation = None
