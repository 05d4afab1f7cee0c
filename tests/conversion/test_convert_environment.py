"""Failures of the machine stop a conversion with one line, never count as a bad source, and `--resume`
completes the run once they are fixed: a full disk (a real tmpfs of a few MB, filled to several levels), a
read-only file system; and a second run on the same --out is refused while the first holds its lock."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import uuid

import pytest

from fixtures.cli import cli
from fixtures.sources import TOPIC_MAP, bags_one_broken, episode_set  # noqa: F401 (the fixture `bags`)
from gfvla_conversion.common.environment_errors import EnvironmentFailure
from gfvla_data.errors import GfvlaError

pytestmark = [pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def reference(bags, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref"
    cli("convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--no-progress")
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    return episode_set(out), size


@pytest.fixture
def small_fs(tmp_path):
    """A 16 MB tmpfs (needs root, as in this project's CI container); unmounted afterwards."""
    d = tmp_path / f"fs-{uuid.uuid4().hex[:6]}"
    d.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(d)], capture_output=True, text=True
    )
    if r.returncode != 0:
        pytest.skip(
            f"cannot mount a tmpfs here ({r.stderr.strip() or r.returncode}); the fault-injection test "
            "covers ENOSPC without one"
        )
    yield d
    subprocess.run(["umount", "-l", str(d)], capture_output=True)


def _fill(fs, leave_bytes: int):
    """Fill `fs` so that about `leave_bytes` stay free."""
    filler = fs / "filler"
    free = shutil.disk_usage(fs).free
    with open(filler, "wb") as fh:
        fh.truncate(0)
        fh.write(b"\0" * max(0, free - leave_bytes))
        fh.flush()
        os.fsync(fh.fileno())
    return filler


def _convert(bags, out, *extra):
    return cli("convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--no-progress", *extra)


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9])
def test_disk_full_stops_the_run_and_resume_completes_it(bags, reference, small_fs, fraction, capsys):
    ref_set, ref_size = reference
    out = small_fs / "ds"
    filler = _fill(small_fs, int(ref_size * fraction))
    with pytest.raises(EnvironmentFailure) as info:
        _convert(bags, out)
    msg = str(info.value)
    assert "\n" not in msg and "no space left on device" in msg and "--resume" in msg
    assert not out.exists()
    report = out.with_name("ds.report.json")
    assert not report.exists()  # no report blaming the sources
    filler.unlink()
    _, rc = _convert(bags, out, "--resume")
    assert rc == 0 and episode_set(out) == ref_set
    rep = json.loads(report.read_text())
    assert [s["source"].rsplit("/", 1)[-1] for s in rep["skipped"]] == ["t1.mcap"]  # only the broken bag


def test_read_only_output_is_one_line(bags, small_fs):
    subprocess.run(["mount", "-o", "remount,ro", str(small_fs)], check=True)
    try:
        with pytest.raises(EnvironmentFailure, match="read-only file system") as info:
            _convert(bags, small_fs / "ds")
        assert "\n" not in str(info.value)
    finally:
        subprocess.run(["mount", "-o", "remount,rw", str(small_fs)], check=True)


def test_a_live_run_holds_the_output(bags, tmp_path):
    from gfvla_conversion.run.output_lock import OutputLock

    out = tmp_path / "ds"
    with OutputLock(out):  # what a conversion running in another process holds
        with pytest.raises(GfvlaError, match="another conversion is writing it") as info:
            _convert(bags, out, "--resume")
        assert "\n" not in str(info.value) and f"pid {os.getpid()}" in str(info.value)
        assert not out.with_name("ds.partial").exists()  # the loser touched nothing
    _, rc = _convert(bags, out)
    assert rc == 0 and not out.with_name("ds.lock").exists()


def test_a_stale_lock_file_does_not_block(bags, tmp_path):
    out = tmp_path / "ds"
    out.with_name("ds.lock").write_text('{"pid": 999999}')  # left by a SIGKILLed run: no flock on it
    _, rc = _convert(bags, out)
    assert rc == 0
