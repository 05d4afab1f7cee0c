"""What gfvla reads of LeRobot's streaming encoder, which has no public API for it: its frame queues, its
threads and its count of dropped frames.

LeRobot built the streaming encoder for live recording: `feed_frame` drops a frame that finds its camera's
queue full (after 0.1 s) and counts it in `_dropped_frames`. A conversion must never drop a frame, and LeRobot
offers no wait, so the writer waits on each queue's own "not full" condition before every frame
(`wait_for_encoders`) and refuses an episode whose count is not zero (`check_no_drops`). Both read private
attributes of LeRobot's `DatasetWriter` (`_streaming_encoder`) and `StreamingVideoEncoder` (`_frame_queues`,
`_threads`, `_dropped_frames`). A LeRobot that renamed one must not turn the wait and the check into silent
no-ops, so `streaming_encoder` looks for every one and stops the conversion with one line naming the missing
attribute (`tests/conversion/test_lerobot_changes.py` checks it against a real `LeRobotDataset`).
"""

from __future__ import annotations

from typing import Any

from gfvla_data.errors import GfvlaError

WRITER_ATTRIBUTE = "_streaming_encoder"  # of LeRobot's DatasetWriter (`LeRobotDataset.writer`)
ENCODER_ATTRIBUTES = ("_frame_queues", "_threads", "_dropped_frames")  # of LeRobot's StreamingVideoEncoder


class EncoderUnreadable(GfvlaError):
    """The installed LeRobot's streaming encoder lacks an attribute the no-drop wait reads."""


def _missing(what: str, name: str) -> EncoderUnreadable:
    from gfvla_conversion.lerobot_changes.version import installed_version

    return EncoderUnreadable(
        f"LeRobot {installed_version()}: its {what} has no `{name}`, which gfvla reads to feed the streaming "
        "video "
        "encoder without dropping frames; install the LeRobot version gfvla is tested with (pip install "
        "lerobot==0.6.1)"
    )


def streaming_encoder(dataset: Any) -> Any:
    """The `StreamingVideoEncoder` of a write-mode `LeRobotDataset`, None when it encodes without one. Raises
    `EncoderUnreadable` when LeRobot's writer or encoder lacks an attribute read here."""
    writer = getattr(dataset, "writer", None)
    if writer is None:
        return None  # a read-mode dataset, or one finalized: nothing is being encoded
    if not hasattr(writer, WRITER_ATTRIBUTE):
        raise _missing("dataset writer", WRITER_ATTRIBUTE)
    encoder = getattr(writer, WRITER_ATTRIBUTE)
    if encoder is None:
        return None  # batch encoding (streaming_encoding=False): LeRobot drops nothing
    for name in ENCODER_ATTRIBUTES:
        if not hasattr(encoder, name):
            raise _missing("streaming video encoder", name)
    return encoder


def wait_for_encoders(dataset: Any, check_s: float = 0.1) -> None:
    """Block until every camera's frame queue of `dataset`'s streaming encoder has room (at once without one).

    Waits on the queue's own "not full" condition, which the encoder thread signals as it takes a frame, so
    the writer wakes the moment there is room instead of polling (polling woke the converting thread hundreds
    of times a second, each time taking the GIL from the encoder threads). Every `check_s` it looks whether
    the encoder thread still runs: a dead one ends the wait at once, and LeRobot's next `feed_frame` raises
    its error."""
    enc = streaming_encoder(dataset)
    if enc is None:
        return
    threads = enc._threads
    for key, q in list(enc._frame_queues.items()):
        with q.not_full:
            while 0 < q.maxsize <= q._qsize():  # q.full() would take the mutex held here
                thread = threads.get(key)
                if thread is None or not thread.is_alive():
                    break
                q.not_full.wait(check_s)


def check_no_drops(dataset: Any, where: str) -> None:
    """Raise if LeRobot's streaming encoder dropped any frame of the episode just saved."""
    enc = streaming_encoder(dataset)
    dropped = {k: n for k, n in (enc._dropped_frames if enc is not None else {}).items() if n}
    if dropped:
        raise RuntimeError(f"{where}: the video encoder dropped frames {dropped}; the episode is incomplete")
