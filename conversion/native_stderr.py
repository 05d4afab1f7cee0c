"""A library runtime's own console chatter, kept off the user's console.

MediaPipe's hand landmarker runs on LiteRT (TensorFlow Lite), which prints a dozen INFO and WARNING lines straight
to the process's native stderr (file descriptor 2) when a landmarker is created, on its first inference and when
it is closed: the environment, the XNNPACK delegate, unaligned model buffers. No switch turns them off
(`GLOG_minloglevel`, `TF_CPP_MIN_LOG_LEVEL`, `ABSL_MIN_LOG_LEVEL` were tried). `filtered_native_stderr` points fd 2
at a temporary file for the duration of such a call and afterwards writes to the real stderr every captured line
that the filter does not recognise as that chatter, so nothing else is lost: what other threads write meanwhile
(a progress bar, a warning) arrives when the call ends, and an error line of the runtime itself is kept.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
from contextlib import contextmanager
from typing import Callable, Iterator

# LiteRT / TFLite info and warning lines, and glog-style info (I) and warning (W) lines; errors (E, F) are kept.
LITERT_CHATTER = re.compile(
    r"(INFO: |WARNING: Logging before InitGoogle\(\)|WARNING: Read-only tensor #\d+ .* unaligned buffer"
    r"|[IW]\d{4} [\d:.]+ +\d+ \S+:\d+\] )")


def is_litert_chatter(line: str) -> bool:
    return LITERT_CHATTER.match(line) is not None


@contextmanager
def filtered_native_stderr(drop: Callable[[str], bool] = is_litert_chatter) -> Iterator[None]:
    """Capture fd 2 while the block runs; then write the captured lines that `drop` does not claim to it."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with tempfile.TemporaryFile() as captured:
            os.dup2(captured.fileno(), 2)
            try:
                yield
            finally:
                sys.stderr.flush()
                os.dup2(saved, 2)
                captured.seek(0)
                text = captured.read().decode("utf-8", errors="replace")
                kept = "".join(line for line in text.splitlines(keepends=True) if not drop(line))
                if kept:
                    os.write(2, kept.encode("utf-8"))
    finally:
        os.close(saved)
