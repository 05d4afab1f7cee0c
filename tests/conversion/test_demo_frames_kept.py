"""KeptFrames: the frames perception decoded are handed to the writer, decoded once, within the memory budget."""

import gc

import numpy as np
import pytest

from gfvla_conversion.readers.demo_frames import FrameBudget, KeptFrames


class CountingSource:
    """A FrameSource of `n` distinct 4x5 RGB frames that counts how often a frame is decoded."""

    height, width = 4, 5

    def __init__(self, n: int = 6) -> None:
        self.n = n
        self.decoded = 0

    def __len__(self) -> int:
        return self.n

    def __iter__(self):
        for i in range(self.n):
            self.decoded += 1
            yield np.full((4, 5, 3), i, dtype=np.uint8)


def expected(n: int = 6) -> list[np.ndarray]:
    return [np.full((4, 5, 3), i, dtype=np.uint8) for i in range(n)]


FRAME = 4 * 5 * 3


def same(frames, n: int = 6) -> bool:
    return len(frames) == n and all(np.array_equal(a, b) for a, b in zip(frames, expected(n)))


def test_perception_pass_is_kept_and_handed_to_the_writer_once():
    src, budget = CountingSource(), FrameBudget(10 * FRAME)
    kept = KeptFrames(src, FRAME, budget)
    assert same([f.copy() for f in kept]) and kept.kept and budget.used == 6 * FRAME
    kept.end_perception()
    assert same(list(kept)) and src.decoded == 6  # the writer's pass decoded nothing
    assert budget.used == 0 and not kept.kept
    assert same(list(kept)) and src.decoded == 12  # a later pass decodes again


def test_perception_gets_read_only_frames_and_the_writer_its_own():
    kept = KeptFrames(CountingSource(), FRAME, FrameBudget(10 * FRAME))
    first = next(iter(kept))
    with pytest.raises(ValueError):
        first[0, 0, 0] = 99  # perception cannot change what the writer receives
    kept = KeptFrames(CountingSource(), FRAME, FrameBudget(10 * FRAME))
    list(kept)
    kept.end_perception()
    frames = list(kept)
    frames[0][0, 0, 0] = 99  # the writer owns its frames
    assert frames[0].flags.writeable


def test_joined_back_ends_share_one_decode():
    src = CountingSource()
    kept = KeptFrames(src, FRAME, FrameBudget(10 * FRAME))
    assert same([f.copy() for f in kept]) and same([f.copy() for f in kept])
    kept.end_perception()
    assert same(list(kept)) and src.decoded == 6


def test_no_room_in_the_budget_decodes_twice_with_the_same_frames():
    src, budget = CountingSource(), FrameBudget(5 * FRAME)  # one frame short of the stream
    kept = KeptFrames(src, FRAME, budget)
    assert same([f.copy() for f in kept]) and not kept.kept and budget.used == 0
    kept.end_perception()
    assert same(list(kept)) and src.decoded == 12


def test_a_pass_stopped_early_keeps_nothing():
    src, budget = CountingSource(), FrameBudget(10 * FRAME)
    kept = KeptFrames(src, FRAME, budget)
    it = iter(kept)
    next(it), next(it)
    it.close()
    assert not kept.kept and budget.used == 0
    kept.end_perception()
    assert same(list(kept)) and src.decoded == 2 + 6


def test_a_stream_never_replayed_or_replayed_in_part_gives_its_budget_back():
    budget = FrameBudget(10 * FRAME)
    kept = KeptFrames(CountingSource(), FRAME, budget)
    list(kept)
    kept.end_perception()
    assert budget.used == 6 * FRAME
    del kept  # a source skipped after perception: its frames and its reservation go with it
    gc.collect()
    assert budget.used == 0
    kept = KeptFrames(CountingSource(), FRAME, budget)
    list(kept)
    kept.end_perception()
    it = iter(kept)
    next(it)
    it.close()  # the writer failed after one frame
    assert budget.used == 0


def test_a_back_end_that_reads_no_frames_keeps_nothing():
    src, budget = CountingSource(), FrameBudget(10 * FRAME)
    kept = KeptFrames(src, FRAME, budget)
    kept.end_perception()
    assert same(list(kept)) and src.decoded == 6 and budget.used == 0


def test_nothing_is_kept_beyond_half_of_the_available_memory(monkeypatch):
    import gfvla_conversion.readers.demo_frames as demo_frames

    monkeypatch.setattr(demo_frames, "available_memory", lambda: 2 * 6 * FRAME - 1)  # half is just short
    src, budget = CountingSource(), FrameBudget(10 * FRAME)
    kept = KeptFrames(src, FRAME, budget)
    list(kept)
    assert not kept.kept and budget.used == 0
    monkeypatch.setattr(demo_frames, "available_memory", lambda: 2 * 6 * FRAME)
    kept = KeptFrames(CountingSource(), FRAME, budget)
    list(kept)
    assert kept.kept


def test_the_budget_is_a_quarter_of_the_memory_between_2_and_8_gib():
    from gfvla_conversion.readers.demo_frames import frame_budget_bytes

    gib = 1 << 30
    assert frame_budget_bytes(24 * gib) == 6 * gib
    assert frame_budget_bytes(4 * gib) == 2 * gib  # a small machine still keeps a 10 s demo
    assert frame_budget_bytes(256 * gib) == 8 * gib
    assert frame_budget_bytes(None) == 2 * gib  # memory not reported


def test_two_24_second_two_camera_demos_are_kept_at_once_on_a_24_gib_machine(monkeypatch):
    """Perception reads the next demo while the writer still holds the one before: a tower demo's four 640x480
    RGB-D streams (712 frames) must fit twice, or each frame is decoded again for the writer."""
    import gfvla_conversion.readers.demo_frames as demo_frames

    monkeypatch.setattr(demo_frames, "available_memory", lambda: 20 << 30)
    budget = FrameBudget(demo_frames.frame_budget_bytes(24 << 30))
    rgb, depth = 480 * 640 * 3, 480 * 640 * 2
    assert all(budget.reserve(712 * nbytes) for _ in range(2) for nbytes in (rgb, rgb, depth, depth))


def test_keep_now_decodes_in_the_calling_thread_for_the_writer():
    src, budget = CountingSource(), FrameBudget(10 * FRAME)
    kept = KeptFrames(src, FRAME, budget)
    assert kept.keep_now() and src.decoded == 6 and budget.used == 6 * FRAME
    assert same(list(kept)) and src.decoded == 6  # the writer's pass decoded nothing
    assert budget.used == 0


def test_keep_now_without_room_decodes_nothing_and_the_writer_decodes():
    src, budget = CountingSource(), FrameBudget(5 * FRAME)
    kept = KeptFrames(src, FRAME, budget)
    assert not kept.keep_now() and src.decoded == 0 and budget.used == 0
    assert same(list(kept)) and src.decoded == 6


class FailingSource(CountingSource):
    def __iter__(self):
        yield from list(super().__iter__())[:3]
        raise RuntimeError("corrupt frame 3")


def test_keep_now_raises_what_decoding_raises_and_gives_the_budget_back():
    budget = FrameBudget(10 * FRAME)
    kept = KeptFrames(FailingSource(), FRAME, budget)
    with pytest.raises(RuntimeError, match="corrupt frame 3"):
        kept.keep_now()
    assert budget.used == 0 and not kept.kept


class SlowSource(CountingSource):
    """Decodes its frames in whatever thread iterates it, one at a time, recording the thread's name."""

    def __init__(self, n: int = 6) -> None:
        super().__init__(n)
        self.threads: set[str] = set()

    def frames(self, ahead: int = 8):
        import threading
        import time

        assert ahead == 0  # the keeper is the thread ahead: no second one
        for frame in super().__iter__():
            self.threads.add(threading.current_thread().name)
            time.sleep(0.002)
            yield frame


def test_start_keeping_decodes_in_the_background_and_perception_follows():
    src, budget = SlowSource(), FrameBudget(10 * FRAME)
    kept = KeptFrames(src, FRAME, budget)
    assert kept.start_keeping() and budget.used == 6 * FRAME
    first = [f.copy() for f in kept]  # frames as they arrive
    assert same(first) and src.threads == {"gfvla-keep-frames"}
    with pytest.raises(ValueError):
        next(iter(kept))[0, 0, 0] = 99  # read-only for perception, as the first pass's frames
    kept.end_perception()
    assert same(list(kept)) and src.decoded == 6 and budget.used == 0  # the writer's pass decoded nothing
    assert not KeptFrames(
        CountingSource(), FRAME, FrameBudget(5 * FRAME)
    ).start_keeping()  # no room: as before


def test_a_stream_being_kept_is_waited_for_by_the_writer():
    src, budget = SlowSource(), FrameBudget(10 * FRAME)
    kept = KeptFrames(src, FRAME, budget)
    kept.start_keeping()
    kept.end_perception()  # a back-end that read none of its frames
    assert same(list(kept)) and src.decoded == 6 and budget.used == 0


class FailingSlowSource(SlowSource):
    def frames(self, ahead: int = 8):
        yield from list(super().frames(ahead))[:3]
        raise RuntimeError("corrupt frame 3")


def test_a_failure_while_keeping_reaches_perception_at_its_frame_and_close_gives_everything_back():
    budget = FrameBudget(10 * FRAME)
    kept = KeptFrames(FailingSlowSource(), FRAME, budget)
    kept.start_keeping()
    got = []
    with pytest.raises(RuntimeError, match="corrupt frame 3"):
        for f in kept:
            got.append(f)
    assert len(got) == 3
    kept.close()
    assert budget.used == 0 and not kept.kept
    budget = FrameBudget(1000 * FRAME)
    kept = KeptFrames(SlowSource(1000), FRAME, budget)
    assert kept.start_keeping()
    kept.close()  # stops decoding at the next frame
    assert budget.used == 0 and 0 < kept.source.decoded < 1000
