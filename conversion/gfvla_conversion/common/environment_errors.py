"""Failures of the machine rather than of a source: a full disk, a read-only or unwritable output.

Such a failure must stop a conversion (every later source would fail the same way) and must never be reported
as a bad source. Libraries do not always let the `OSError` through: LeRobot's image writer logs and swallows
it (the truncated PNG then fails to decode as `UnidentifiedImageError`), its streaming encoder re-raises it as
a `RuntimeError` carrying only the message, pyarrow raises `OSError` without an errno. So a failure is
classified by (1) an `OSError` with one of `ERRNOS` anywhere in the exception's cause/context chain, (2) the
operating system's message for one of them anywhere in that chain's text, and, where neither says so, (3) a
probe: a small file written and synced in the output directory, which fails the same way when the disk is full
or read-only.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

from gfvla_data.errors import GfvlaError

ERRNOS: dict[int, str] = {
    errno.ENOSPC: "no space left on device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
}
# The C library's strerror texts, as they appear in messages that lost the errno.
_TEXTS = {os.strerror(e).lower(): e for e in ERRNOS}
PROBE_BYTES = 1 << 20  # more than one encoded frame or temporary PNG: fails where the write that failed did


class EnvironmentFailure(GfvlaError):
    """The run stopped because of the machine (disk full, read-only, permissions); `--resume` continues it."""

    def __init__(self, message: str, errno_code: int | None = None):
        super().__init__(message)
        self.errno = errno_code

    def __reduce__(self):  # crosses process boundaries (the ranks child hands its error to the parent)
        return type(self), (str(self), self.errno)


def _chain(exc: BaseException):
    seen: set[int] = set()
    todo = [exc]
    while todo:
        e = todo.pop()
        if e is None or id(e) in seen:
            continue
        seen.add(id(e))
        yield e
        todo += [e.__cause__, e.__context__]


def environment_errno(exc: BaseException) -> tuple[int, str | None] | None:
    """(errno, file name or None) when `exc` or anything in its chain is a machine failure; else None."""
    for e in _chain(exc):
        if isinstance(e, OSError) and e.errno in ERRNOS:
            return e.errno, e.filename if isinstance(e.filename, str) else None
    for e in _chain(exc):
        text = str(e).lower()
        for needle, code in _TEXTS.items():
            if needle in text:
                return code, None
    return None


def probe_writable(directory: Path, size: int = PROBE_BYTES) -> tuple[int, str] | None:
    """(errno, probe path) when `size` bytes cannot be written and synced in `directory`; None when they can."""
    directory = Path(directory)
    while not directory.exists() and directory != directory.parent:
        directory = directory.parent
    probe = directory / f".gfvla-space-probe-{os.getpid()}"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            block = b"\0" * (1 << 20)
            left = size
            while left > 0:
                left -= os.write(fd, block[: min(left, len(block))])
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        if exc.errno in ERRNOS:
            return exc.errno, str(probe)
        raise
    finally:
        try:
            probe.unlink()
        except OSError:
            pass
    return None


def classify(exc: BaseException, output_dir: Path, probe: bool | None = None) -> EnvironmentFailure | None:
    """The `EnvironmentFailure` that `exc` really is (see the module docstring), or None for any other error.

    `probe` (default: only for errors that are not a `GfvlaError`, i.e. not one of the readers' own verdicts
    on a source) also writes the probe file when the exception itself names no machine failure."""
    if isinstance(exc, EnvironmentFailure):
        return exc
    found = environment_errno(exc)
    if probe is None:
        probe = not isinstance(exc, GfvlaError)
    if found is None and probe:
        found = probe_writable(output_dir)
        if found is not None:
            found = (found[0], None)
    if found is None:
        return None
    code, filename = found
    return EnvironmentFailure(describe(code, Path(output_dir), filename), code)


def describe(code: int, output_dir: Path, filename: str | None = None) -> str:
    what = ERRNOS.get(code, os.strerror(code).lower())
    at = f" (writing {filename})" if filename else ""
    if code in (errno.ENOSPC, errno.EDQUOT):
        fix = "free space there"
    elif code == errno.EROFS:
        fix = "write to a writable file system"
    else:
        fix = "fix the permissions"
    return (
        f"{output_dir}: {what}{at}; the run stopped and no source was marked bad: {fix} and rerun the same "
        "command with --resume"
    )
