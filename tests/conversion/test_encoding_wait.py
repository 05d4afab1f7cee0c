"""The writer's wait for room in LeRobot's streaming encoder queues: it returns once a frame was taken (woken
by the queue, not by polling), ends at once when the encoder thread died, and behind it LeRobot's feed_frame
drops no frame of an encoder slower than its 0.1 s put timeout."""

from __future__ import annotations

import queue
import threading
import time
from types import SimpleNamespace

import numpy as np

from gfvla_conversion.lerobot_changes.streaming_encoder import check_no_drops, wait_for_encoders


def _dataset(q: queue.Queue, thread: threading.Thread | None) -> SimpleNamespace:
    enc = SimpleNamespace(
        _frame_queues={"cam": q}, _threads={"cam": thread} if thread else {}, _dropped_frames={}
    )
    return SimpleNamespace(writer=SimpleNamespace(_streaming_encoder=enc))


def test_waits_until_the_encoder_takes_a_frame():
    q: queue.Queue = queue.Queue(maxsize=2)
    q.put(1)
    q.put(2)
    taken = threading.Event()

    def encoder():
        time.sleep(0.3)
        q.get()
        taken.set()
        time.sleep(5)  # still alive after taking the frame

    t = threading.Thread(target=encoder, daemon=True)
    t.start()
    wait_for_encoders(_dataset(q, t), check_s=10.0)  # a long check interval: only the queue's signal wakes it
    assert taken.is_set()
    assert not q.full()


def test_a_dead_encoder_ends_the_wait():
    q: queue.Queue = queue.Queue(maxsize=1)
    q.put(1)
    dead = threading.Thread(target=lambda: None)
    dead.start()
    dead.join()
    t0 = time.monotonic()
    wait_for_encoders(_dataset(q, dead))
    assert time.monotonic() - t0 < 5
    assert q.full()  # nothing took the frame: LeRobot's feed_frame raises the thread's error next


def test_no_encoder_is_a_no_op():
    wait_for_encoders(SimpleNamespace(writer=SimpleNamespace(_streaming_encoder=None)))
    wait_for_encoders(SimpleNamespace())


def test_a_slow_encoder_drops_no_frame():
    """LeRobot's own feed_frame (which drops a frame that finds the queue full for 0.1 s) behind the wait,
    with an encoder slower than that per frame and a one-frame queue."""
    from lerobot.datasets.video_utils import StreamingVideoEncoder

    n = 6
    q: queue.Queue = queue.Queue(maxsize=1)
    got = []

    def encoder():
        while True:
            time.sleep(0.15)
            item = q.get()
            if item is None:
                return
            got.append(item)

    t = threading.Thread(target=encoder, daemon=True)
    t.start()
    enc = SimpleNamespace(
        _episode_active=True,
        _threads={"cam": t},
        _frame_queues={"cam": q},
        _result_queues={"cam": queue.Queue()},
        _dropped_frames={},
    )
    ds = SimpleNamespace(writer=SimpleNamespace(_streaming_encoder=enc))
    for i in range(n):
        wait_for_encoders(ds)
        StreamingVideoEncoder.feed_frame(enc, "cam", np.full((2, 2, 3), i, dtype=np.uint8))
    q.put(None)
    t.join(10)
    check_no_drops(ds, "wait test")
    assert [int(x[0, 0, 0]) for x in got] == list(range(n))
