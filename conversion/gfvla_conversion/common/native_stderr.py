"""A library runtime's own console chatter, kept off the user's console.

MediaPipe's hand landmarker runs on LiteRT (TensorFlow Lite), which prints a dozen INFO and WARNING lines
straight to the process's native stderr (file descriptor 2) when a landmarker is created, on its inferences
(mostly the first; an unaligned input buffer on whichever meets one) and when it is closed: the environment,
the XNNPACK delegate, unaligned model buffers. No switch turns them off (`GLOG_minloglevel`,
`TF_CPP_MIN_LOG_LEVEL`, `ABSL_MIN_LOG_LEVEL` were tried). `NativeStderrFilter.capturing` points fd 2 at a
temporary file for the duration of such a call and afterwards writes to the real stderr every captured line
that the filter does not recognise as that chatter, so nothing else is lost: what other threads write
meanwhile (a progress bar, a warning) arrives when the call ends, and an error line of the runtime itself is kept.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import IO

# LiteRT / TFLite info and warning lines, and glog-style info (I) and warning (W) lines; errors (E, F) are kept.
LITERT_CHATTER = re.compile(
    r"(INFO: |WARNING: Logging before InitGoogle\(\)|WARNING: Read-only tensor #\d+ .* unaligned buffer"
    r"|[IW]\d{4} [\d:.]+ +\d+ \S+:\d+\] )"
)


def is_litert_chatter(line: str) -> bool:
    return LITERT_CHATTER.match(line) is not None


class NativeStderrFilter:
    """One scratch file for many short captures: `capturing()` points fd 2 at it while its block runs, then
    writes to the real stderr every captured line that `drop` does not claim. Cheap enough (a few system
    calls) to wrap every inference of a video, which matters because LiteRT prints some of its warnings on
    whichever inference first meets the condition (an input buffer that happens to be unaligned), not always
    on the first."""

    def __init__(self, drop: Callable[[str], bool] = is_litert_chatter):
        self.drop = drop
        self._scratch: IO[bytes] | None = None

    def __enter__(self) -> NativeStderrFilter:
        self._scratch = tempfile.TemporaryFile()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._scratch is not None:
            self._scratch.close()
            self._scratch = None

    @contextmanager
    def capturing(self) -> Iterator[None]:
        scratch = self._scratch
        if scratch is None:
            raise RuntimeError("NativeStderrFilter.capturing() outside its with-block")
        sys.stderr.flush()
        saved = os.dup(2)
        try:
            os.dup2(scratch.fileno(), 2)
            try:
                yield
            finally:
                sys.stderr.flush()
                os.dup2(saved, 2)
                kept = "".join(
                    line
                    for line in _take_all(scratch.fileno()).splitlines(keepends=True)
                    if not self.drop(line)
                )
                if kept:
                    os.write(2, kept.encode("utf-8"))
        finally:
            os.close(saved)


def _take_all(fd: int) -> str:
    """Everything written to the scratch file since the last take; empties it for the next capture."""
    if os.lseek(fd, 0, os.SEEK_CUR) == 0:
        return ""
    os.lseek(fd, 0, os.SEEK_SET)
    chunks = []
    while chunk := os.read(fd, 1 << 16):
        chunks.append(chunk)
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)
    return b"".join(chunks).decode("utf-8", errors="replace")
