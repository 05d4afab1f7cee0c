"""Where recordings go: a .rrd file written atomically, a spawned viewer, or a gRPC + web server."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import rerun as rr

from gfvla_data.errors import GfvlaError

LogFn = Callable[[rr.RecordingStream], None]


def check_output(path: Path, force: bool) -> None:
    if path.suffix != ".rrd":
        raise GfvlaError(
            f"{path}: a recording file ends in .rrd; pass e.g. --save {path.with_suffix('.rrd').name}"
        )
    if path.exists() and not force:
        raise GfvlaError(f"{path}: exists; choose another --save path or pass --force")
    if not path.parent.is_dir():
        raise GfvlaError(f"{path}: folder {path.parent} does not exist; create it first")


def save(recordings: list[tuple[rr.RecordingStream, LogFn]], path: Path) -> Path:
    """Log every recording into `path`: one recording per episode; several are merged into one file (the
    viewer then offers them in its recording selector). Written under a temporary name and renamed at the end."""
    with tempfile.TemporaryDirectory(prefix="gfvla-view-", dir=path.parent) as scratch:
        parts = []
        for i, (rec, log) in enumerate(recordings):
            part = Path(scratch) / f"{i:05d}.rrd"
            rec.save(part)
            log(rec)
            rec.flush()
            rec.disconnect()  # closes the file sink: writes the footer
            parts.append(part)
        return write_parts(parts, path)


def write_parts(
    parts: list[Path], path: Path, hint: str = "view the episodes one at a time with --episode N"
) -> Path:
    """One finished .rrd per recording into `path`: one part moved, several merged (`hint`: what to do when the
    merge fails); under a temporary name, renamed at the end, so `path` is whole or absent."""
    tmp = path.with_name(f".{path.name}.partial")
    try:
        if len(parts) == 1:
            shutil.move(parts[0], tmp)
        else:
            merge(parts, tmp, hint)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def merge(parts: list[Path], out: Path, hint: str) -> None:
    cmd = [sys.executable, "-m", "rerun", "rrd", "merge", *map(str, parts), "-o", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        out.unlink(missing_ok=True)
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["?"]
        raise GfvlaError(f"rerun rrd merge failed ({tail[0]}); {hint}")


def spawn_viewer(rec: rr.RecordingStream, file_option: str = "--save FILE.rrd") -> None:
    """Stream `rec` into a rerun viewer started on this machine; one line naming `file_option` if none starts."""
    try:
        rec.spawn()
    except Exception as exc:  # no viewer binary / no display
        raise GfvlaError(
            f"cannot start the rerun viewer ({exc}); use {file_option} and open it elsewhere"
        ) from None


def spawn(recordings: list[tuple[rr.RecordingStream, LogFn]]) -> None:
    for rec, log in recordings:
        spawn_viewer(rec)
        log(rec)
        rec.flush()


def serve(
    recordings: list[tuple[rr.RecordingStream, LogFn]], grpc_port: int | None, web_port: int | None
) -> None:
    """A gRPC server holding the recordings plus a web viewer connected to it; runs until Ctrl-C."""
    url = None
    for rec, log in recordings:
        if url is None:
            url = rec.serve_grpc(grpc_port=grpc_port)
        else:
            rec.connect_grpc(url)
        log(rec)
        rec.flush()
    rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=url)
    print(
        f"serving {len(recordings)} recording(s) at {url}; web viewer on port {web_port or 9090}; Ctrl-C "
        "stops",
        file=sys.stderr,
    )
    while True:
        time.sleep(1.0)
