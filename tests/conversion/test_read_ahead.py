"""Camera frames decoded ahead in a background thread come in order, raise where the stream failed, and stop
(closing the stream) when the consumer stops early."""

from __future__ import annotations

import threading
import time

import pytest

from gfvla_conversion.common.prefetch import read_ahead
from gfvla_data.errors import GfvlaError


def test_frames_come_in_order_and_ahead_of_the_consumer():
    produced = []

    def stream():
        for i in range(50):
            produced.append(i)
            yield i

    it = read_ahead(stream(), depth=4)
    assert next(it) == 0
    deadline = time.monotonic() + 5
    while len(produced) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert len(produced) >= 5  # decoded while the consumer held frame 0
    assert [0] + list(it) == list(range(50))


def test_an_error_is_raised_where_its_frame_would_have_been():
    def stream():
        yield "a"
        yield "b"
        raise GfvlaError("rgb.mp4: decoding failed")

    seen = []
    with pytest.raises(GfvlaError, match="decoding failed"):
        for x in read_ahead(stream(), depth=8):
            seen.append(x)
    assert seen == ["a", "b"]


def test_stopping_early_stops_the_thread_and_closes_the_stream():
    closed = threading.Event()

    def stream():
        try:
            i = 0
            while True:
                yield i
                i += 1
        finally:
            closed.set()  # the file of a real stream is closed here

    before = set(threading.enumerate())
    it = read_ahead(stream(), depth=2)
    assert [next(it) for _ in range(3)] == [0, 1, 2]
    (worker,) = [t for t in set(threading.enumerate()) - before if t.name == "gfvla-frames-ahead"]
    it.close()
    assert closed.wait(5)
    worker.join(5)
    assert not worker.is_alive()


def _alive(name: str) -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == name and t.is_alive()]


def test_closing_the_source_prefetch_waits_for_the_read_in_progress():
    """A read still running in native code when the interpreter exits is killed there (OpenCV's and LLVM's C++
    catches then abort the process): closing the prefetch returns only once the read in progress has ended."""
    from contextlib import closing

    from gfvla_conversion.common.prefetch import prefetched

    started, finished = threading.Event(), threading.Event()

    def read(i):
        if i == 1:
            started.set()
            time.sleep(0.5)
            finished.set()
        return i

    with closing(prefetched(range(5), read)) as ahead:
        for _i, take in ahead:
            assert take() == 0
            assert started.wait(5)
            break
    assert finished.is_set() and not _alive("gfvla-read-ahead")


def test_a_run_stopped_by_an_error_leaves_no_reader_running(tmp_path, monkeypatch):
    """`gfvla convert` stopped after its first source (the dataset writer cannot be imported): when the error
    reaches the caller no source is still being read in the background."""
    from fixtures.sources import TOPIC_MAP, make_bags
    from gfvla_conversion.run import convert_chunk
    from gfvla_conversion.run.convert import ConvertOptions, convert
    from gfvla_conversion.write.background_import import WriterUnavailable

    def unavailable():
        raise WriterUnavailable("LeRobot's dataset writer cannot be imported (test)")

    monkeypatch.setattr(convert_chunk, "writer_class", unavailable)
    bags = make_bags(tmp_path / "bags", n=4, duration=1.0)
    with pytest.raises(WriterUnavailable):
        convert(
            ConvertOptions("trials", [bags], tmp_path / "ds", topic_map=TOPIC_MAP, workers=1, progress=False)
        )
    assert not _alive("gfvla-read-ahead")


def test_depth_zero_decodes_in_the_consumers_thread_when_asked():
    produced, threads, closed = [], set(), []

    def stream():
        try:
            for i in range(5):
                produced.append(i)
                threads.add(threading.current_thread().name)
                yield i
        finally:
            closed.append(True)

    it = read_ahead(stream(), depth=0)
    assert next(it) == 0
    time.sleep(0.05)
    assert produced == [0]  # nothing ahead
    assert next(it) == 1 and threads == {threading.current_thread().name}
    it.close()
    assert closed == [True]  # the stream is closed with the consumer
