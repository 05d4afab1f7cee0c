"""One writer per output: an exclusive lock on `<out>.lock` held for the whole of a run.

Two runs on the same `--out` (two `--resume` runs, say) would write into the same `<out>.partial` and each
discard the other's chunks. The lock is `flock` on a file beside the output: the kernel releases it when its
holder exits in any way (SIGKILL included), so a stale lock never blocks a rerun. The file records the
holder's pid and command line for the refusal message; it is removed by the holder when it is done.
"""

from __future__ import annotations

import fcntl
import json
import os
import sys
import time
from pathlib import Path

from gfvla_data.errors import GfvlaError


def lock_path(out: Path) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".lock")


class OutputLock:
    """`with OutputLock(out):` — refuses at once (one-line GfvlaError) while another live run holds it."""

    def __init__(self, out: str | Path):
        self.out = Path(out)
        self.path = lock_path(self.out)
        self._fd: int | None = None

    def acquire(self) -> OutputLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(fd)
                os.close(fd)
                raise GfvlaError(
                    f"{self.out}: another conversion is writing it ({holder}); wait for it to end "
                    f"or stop it, then rerun (its lock is {self.path})"
                ) from None
            except OSError:
                os.close(fd)
                raise
            # The holder before us may have removed the file after we opened it: lock the file that is there.
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(
            fd,
            json.dumps(
                {
                    "pid": os.getpid(),
                    "started": time.strftime("%Y-%m-%d %H:%M:%S"),
                    "command": " ".join(sys.argv),
                }
            ).encode(),
        )
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            pass  # a read-only parent: the released flock is what matters
        os.close(self._fd)  # closing releases the flock
        self._fd = None

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int) -> str:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        d = json.loads(os.read(fd, 4096).decode() or "{}")
        return f"pid {d.get('pid', '?')}, started {d.get('started', '?')}"
    except (OSError, ValueError):
        return "pid unknown"
