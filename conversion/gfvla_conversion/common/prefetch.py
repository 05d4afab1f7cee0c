"""Work ahead of the consumer in background threads: the next source while the current one is written
(`prefetched`), and the next frames of a camera stream while the current one is processed (`read_ahead`).

Reading a demo is mostly perception (video decoding, ArUco detection, PnP) and writing is mostly video
encoding; both run in C code that releases the GIL, so on two cores they overlap. Results come back in order;
an exception raised while reading an item is re-raised when that item is taken, so error handling is the
caller's as before.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


class _Failed:
    def __init__(self, exc: BaseException):
        self.exc = exc


def prefetched[T, R](items: Iterable[T], read: Callable[[T], R]) -> Iterator[tuple[T, Callable[[], R]]]:
    """Yield `(item, take)` in order, where `take()` returns `read(item)` or raises what it raised; `read` of
    the next item runs in a background thread meanwhile. Closing the generator early (use
    `contextlib.closing`, so that an exception closes it at once) waits for the read in progress to end: a
    thread still inside native code when the interpreter exits is killed there, and in C++ code that catches
    everything (OpenCV, LLVM) that aborts the process (`FATAL: exception not rethrown`) instead of letting it
    exit with its message."""
    items = list(items)
    results: queue.Queue = queue.Queue(maxsize=1)
    stop = threading.Event()

    def work() -> None:
        for item in items:
            if stop.is_set():
                return
            try:
                value = read(item)
            except BaseException as exc:  # noqa: BLE001 -- handed to the consumer
                value = _Failed(exc)
            while not stop.is_set():
                try:
                    results.put(value, timeout=0.1)
                    break
                except queue.Full:
                    continue

    thread = threading.Thread(target=work, name="gfvla-read-ahead", daemon=True)
    thread.start()
    try:
        for item in items:
            value = results.get()

            def take(value=value):
                if isinstance(value, _Failed):
                    raise value.exc
                return value

            yield item, take
    finally:
        stop.set()
        thread.join()


_END = object()


def read_ahead[T](frames: Iterable[T], depth: int = 8) -> Iterator[T]:
    """Iterate `frames` with a background thread keeping up to `depth` items decoded ahead of the consumer.

    For camera streams: decoding (PyAV, OpenCV's imread/imdecode) releases the GIL, so it runs beside the
    consumer's work (detection, LeRobot's add_frame) instead of between its steps. Items come in order; an
    exception raised by the stream is raised where its item would have been; when the consumer stops early the
    thread stops too (after the item it is decoding, waited for as in `prefetched`) and closes the stream's
    iterator (its file). `depth` 0: no thread, each item is decoded in the consumer's thread when asked for."""
    if depth < 1:
        yield from frames
        return
    items: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(value) -> bool:
        while not stop.is_set():
            try:
                items.put(value, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        it = iter(frames)
        end: object = _END
        try:
            for item in it:
                if not put(item):
                    return
        except BaseException as exc:  # noqa: BLE001 -- handed to the consumer
            end = _Failed(exc)
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()
        put(end)

    thread = threading.Thread(target=work, name="gfvla-frames-ahead", daemon=True)
    thread.start()
    try:
        while True:
            item = items.get()
            if item is _END:
                return
            if isinstance(item, _Failed):
                raise item.exc
            yield item
    finally:
        stop.set()
        thread.join()
