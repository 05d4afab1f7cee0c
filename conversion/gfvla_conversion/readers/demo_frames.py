"""Lazy camera streams of a demonstration folder: RGB from an MP4 (PyAV) or an image folder, depth from 16-bit PNGs.

Each object opens its file(s) only while iterated and yields one frame at a time (a background thread decodes
a few frames ahead: `prefetch.read_ahead`). Problems the user can fix (truncated or unreadable video, wrong
frame count, bad depth PNG) raise a one-line `GfvlaError` naming the file.

A demo's streams are read twice, by perception and then by the dataset writer; decoding them costs as much as
the ArUco detection. `KeptFrames` keeps the frames of perception's pass and hands the same frames to the
writer, so each frame is decoded once, within `FRAME_BUDGET` (decoded frames held at once by the whole
process; at 640x480 RGB-D two cameras take 3.1 MB a frame, 92 MB a second of video). A stream that does not
fit is decoded again, as before: what is written is the same either way. The budget is a quarter of the
machine's memory, between 2 and 8 GiB (`frame_budget_bytes`): perception reads the next demo while the writer
still holds the frames of the one before, so two demos are held at once. A fixed 2 GiB could not hold two
24 s two-camera demos (2.2 GB each): the writer decoded the tower demos' streams again, and the oblique depth,
read by two joined back-ends, was decoded three times (the conversion took 9-18 % more CPU; docs/perception.md).

`KeptFrames.start_keeping` decodes a whole stream in a background thread at once, and perception takes the
frames as they arrive. The first demo of a command is read that way: decoding (PyAV, OpenCV's imread) holds
the interpreter lock only between frames, so its frames are decoded while the command still imports torch,
which the rest of reading waits for (`background_import`), on the core the import leaves idle. Later demos are
decoded as perception reads them (all of a demo at once ahead of perception made the conversion no faster and
used more CPU).
"""

from __future__ import annotations

import threading
import weakref
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gfvla_conversion.common.errors import exception_line
from gfvla_conversion.common.prefetch import read_ahead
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
    def open(cls, path: str | Path, expected: int | None = None) -> VideoFrames:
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
            raise GfvlaError(
                f"{path}: cannot be opened as a video ({exception_line(exc)}); re-encode or re-record it"
            ) from None
        if expected is None:
            expected = counted if counted > 0 else sum(1 for _ in cls(path, height, width, 0)._decode())
        if counted > 0 and counted < expected:
            raise GfvlaError(
                f"{path}: has {counted} frames but meta.json says num_frames={expected}; "
                "the video is truncated: re-record or fix num_frames"
            )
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
            raise GfvlaError(
                f"{self.path}: decoding failed ({exception_line(exc)}); the video is damaged: "
                "re-encode or re-record it"
            ) from None

    def __iter__(self) -> Iterator[np.ndarray]:
        return self.frames()

    def frames(self, ahead: int = 8) -> Iterator[np.ndarray]:
        """The frames, `ahead` of them decoded in advance by a background thread (0: decoded when asked for)."""
        n = 0
        for frame in read_ahead(self._decode(), ahead):
            if n == self.expected:
                return  # extra trailing frames (encoder padding) are not part of the episode
            yield frame
            n += 1
        if n < self.expected:
            raise GfvlaError(
                f"{self.path}: decoded only {n} of {self.expected} frames; the video is truncated: "
                "re-record it or fix num_frames in meta.json"
            )


def _sorted_images(folder: Path, suffixes: tuple[str, ...]) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in suffixes)


@dataclass
class ImageFolderFrames:
    """RGB frames stored as one image per frame (sorted by name)."""

    files: list[Path]
    height: int
    width: int

    @classmethod
    def open(cls, folder: str | Path, expected: int | None = None) -> ImageFolderFrames:
        folder = Path(folder)
        files = _sorted_images(folder, IMAGE_SUFFIXES)
        if not files:
            raise GfvlaError(
                f"{folder}: no .png/.jpg frames; put one image per frame there or provide rgb.mp4"
            )
        if expected is not None and len(files) != expected:
            raise GfvlaError(
                f"{folder}: has {len(files)} frames but meta.json says num_frames={expected}; "
                "add the missing frames or fix num_frames"
            )
        first = _read_rgb(files[0])
        return cls(files, int(first.shape[0]), int(first.shape[1]))

    def __len__(self) -> int:
        return len(self.files)

    def __iter__(self) -> Iterator[np.ndarray]:
        return self.frames()

    def frames(self, ahead: int = 8) -> Iterator[np.ndarray]:
        """The frames, `ahead` of them decoded in advance by a background thread (0: decoded when asked for)."""
        for f, img in read_ahead(((f, _read_rgb(f)) for f in self.files), ahead):
            if img.shape[:2] != (self.height, self.width):
                raise GfvlaError(
                    f"{f}: is {img.shape[1]}x{img.shape[0]}, other frames are {self.width}x{self.height}; "
                    "all frames of a camera need one size"
                )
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
    def open(cls, folder: str | Path, expected: int) -> DepthFrames:
        folder = Path(folder)
        files = _sorted_images(folder, (".png",))
        if len(files) != expected:
            raise GfvlaError(
                f"{folder}: has {len(files)} depth frames but the video has {expected}; "
                "write one depth PNG per RGB frame (or remove the depth folder)"
            )
        first = _read_depth(files[0])
        return cls(files, int(first.shape[0]), int(first.shape[1]))

    def __len__(self) -> int:
        return len(self.files)

    def __iter__(self) -> Iterator[np.ndarray]:
        return self.frames()

    def frames(self, ahead: int = 8) -> Iterator[np.ndarray]:
        """The frames, `ahead` of them decoded in advance by a background thread (0: decoded when asked for)."""
        return read_ahead((_read_depth(f) for f in self.files), ahead)


def _read_depth(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise GfvlaError(f"{path}: cannot be read as a PNG; replace the file")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise GfvlaError(
            f"{path}: depth must be a single-channel 16-bit PNG in millimetres, got {img.dtype} "
            f"with {1 if img.ndim == 2 else img.shape[2]} channel(s); re-export it"
        )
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


def _meminfo(key: str) -> int | None:
    """A field of /proc/meminfo in bytes; None where the system does not report it."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith(f"{key}:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def available_memory() -> int | None:
    """MemAvailable in bytes; None where the system does not report it."""
    return _meminfo("MemAvailable")


def total_memory() -> int | None:
    """MemTotal in bytes; None where the system does not report it."""
    return _meminfo("MemTotal")


MIN_FRAME_BUDGET = 2 << 30  # a 10 s two-camera RGB-D demo at 640x480 takes 0.9 GiB
MAX_FRAME_BUDGET = 8 << 30  # two 40 s demos of that kind


def frame_budget_bytes(total: int | None) -> int:
    """A quarter of the machine's memory `total` (bytes), between 2 and 8 GiB; 2 GiB where it is unknown. Each
    conversion worker is a process with its own budget, and `FrameBudget` also refuses a stream that would take
    more than half of the memory available when it starts, so a smaller machine keeps less, never more."""
    if total is None:
        return MIN_FRAME_BUDGET
    return max(MIN_FRAME_BUDGET, min(MAX_FRAME_BUDGET, total // 4))


FRAME_BUDGET = FrameBudget(frame_budget_bytes(total_memory()))


class _Reservation:
    """The bytes one stream holds of a budget; whatever is left is given back when the stream is dropped."""

    def __init__(self, budget: FrameBudget, nbytes: int) -> None:
        self.budget, self.nbytes = budget, nbytes

    def give_back(self, nbytes: int | None = None) -> None:
        n = self.nbytes if nbytes is None else min(nbytes, self.nbytes)
        self.nbytes -= n
        self.budget.release(n)


def _read_only(frame: np.ndarray) -> np.ndarray:
    """A view of `frame` that perception cannot write through (the writer gets the frame itself later)."""
    view = frame.view()
    view.flags.writeable = False
    return view


class _Keeper:
    """A background thread decoding a whole stream into `store`, which passes read while it grows."""

    def __init__(self, source, store: deque) -> None:
        self.store = store
        self.changed = threading.Condition()
        self.done = False
        self.error: BaseException | None = None
        self._stop = threading.Event()
        frames = source.frames(ahead=0) if hasattr(source, "frames") else iter(source)
        self._thread = threading.Thread(
            target=self._run, args=(frames,), name="gfvla-keep-frames", daemon=True
        )
        self._thread.start()

    def _run(self, frames: Iterator[np.ndarray]) -> None:
        try:
            for frame in frames:
                if self._stop.is_set():
                    break
                with self.changed:
                    self.store.append(frame)
                    self.changed.notify_all()
        except BaseException as exc:  # noqa: BLE001 -- raised by the pass that reaches the frame
            self.error = exc
        finally:
            close = getattr(frames, "close", None)
            if close is not None:
                close()
            with self.changed:
                self.done = True
                self.changed.notify_all()

    def frames(self) -> Iterator[np.ndarray]:
        """Every frame, as soon as it is decoded; raises what decoding raised where its frame would have been."""
        i = 0
        while True:
            with self.changed:
                while i >= len(self.store) and not self.done:
                    self.changed.wait()
                if i < len(self.store):
                    frame = self.store[i]
                elif self.error is not None:
                    raise self.error
                else:
                    return
            i += 1
            yield frame

    def finish(self, stop: bool = False) -> None:
        """Wait for the thread to end (at the next frame with `stop`)."""
        if stop:
            self._stop.set()
        self._thread.join()


class KeptFrames:
    """A camera stream (`FrameSource`) whose frames, decoded by the first complete pass over it
    (perception's), are kept and yielded again by the first pass after `end_perception()` (the writer's), then
    released frame by frame.

    Before `end_perception()` a pass gets read-only views, so perception cannot change what the writer
    receives; further perception passes (joined back-ends) replay the kept frames too. A pass stopped early
    keeps nothing. When the budget has no room for the whole stream (`frame_bytes` x frames) nothing is kept
    and every pass decodes, as the plain stream does. `start_keeping()` decodes the whole stream in a
    background thread instead, from then on: perception's passes take its frames as they arrive, and the
    writer's gets them all."""

    def __init__(self, source, frame_bytes: int, budget: FrameBudget = FRAME_BUDGET) -> None:
        self.source = source
        self.height, self.width = source.height, source.width
        self.frame_bytes = frame_bytes
        self.budget = budget
        self._kept: deque[np.ndarray] | None = None  # complete once len == len(source)
        self._reservation: _Reservation | None = None
        self._tried = False  # a pass has tried to keep the frames (once only)
        self._perceiving = True
        self._keeper: _Keeper | None = None  # decoding the stream into _kept (start_keeping)

    def __len__(self) -> int:
        return len(self.source)

    @property
    def kept(self) -> bool:
        """Whether the frames are held, complete, for a replay."""
        return self._kept is not None and len(self._kept) == len(self.source)

    def start_keeping(self) -> bool:
        """Start decoding the whole stream in a background thread and keep it (as a complete perception pass
        would); perception's passes then take the frames as they are decoded. Starts nothing and returns False
        when a pass has already tried to keep the stream or the budget has no room."""
        if self._tried or not self._reserve():
            return False
        self._tried = True
        self._keeper = _Keeper(self.source, self._kept)
        return True

    def end_perception(self) -> None:
        """Perception is done: the next pass replays the kept frames (if complete) and releases them. A stream
        being kept is waited for: the writer needs its frames anyway."""
        self._finish_keeping()
        self._perceiving = False
        if not self.kept:
            self._drop()

    def close(self) -> None:
        """Nothing more will be read (the source failed): stop decoding and give back the frames and the budget."""
        self._finish_keeping(stop=True)
        self._perceiving = False
        self._drop()

    def _finish_keeping(self, stop: bool = False) -> None:
        keeper, self._keeper = self._keeper, None
        if keeper is not None:
            keeper.finish(stop)

    def keep_now(self) -> bool:
        """Decode the whole stream now, in the calling thread, and keep it for the writer's pass (as a
        perception pass followed by `end_perception()` does). Decodes nothing and returns False when the
        budget has no room (the writer's pass then decodes, as the plain stream does). Raises what decoding raises."""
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
        if self._keeper is not None:
            return self._follow(self._keeper)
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
        weakref.finalize(
            self, reservation.give_back
        )  # a stream dropped unread (a skipped source) gives it back
        self._reservation, self._kept = reservation, deque()
        return True

    def _keep(self) -> Iterator[np.ndarray]:
        if not self._reserve():
            yield from self.source
            return
        try:
            for frame in self.source:
                self._kept.append(frame)
                yield _read_only(frame)
        finally:
            if not self.kept:
                self._drop()

    def _follow(self, keeper: _Keeper) -> Iterator[np.ndarray]:
        for frame in keeper.frames():
            yield _read_only(frame)

    def _replay(self) -> Iterator[np.ndarray]:
        for frame in list(self._kept or ()):
            yield _read_only(frame)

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
