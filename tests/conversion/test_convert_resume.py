"""Crash safety: a conversion SIGKILLed at several points (inside the only chunk of a one-worker run, after k
complete chunks, during the aggregation of several chunks) and rerun with --resume ends with exactly the
episode set of an uninterrupted run (which here runs on datatrove's local executor with 2 workers: two chunks,
aggregated)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from fixtures.cli import cli
from fixtures.sources import TOPIC_MAP, episode_set, make_bags

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("bags")
    make_bags(d, n=4, duration=1.0, broken=2)
    # different content per bag: the episode set tells them apart
    for i, p in enumerate(sorted(d.glob("*.mcap"))):
        if i != 2:
            from fixtures.bagmaker import write_trial

            write_trial(p, duration=1.0 + 0.2 * i)
    return d


@pytest.fixture(scope="module")
def reference(bags, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref"
    cli("convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--workers", "2", "--no-progress")
    return episode_set(out)


def complete_chunks(partial):
    d = partial / "chunks"
    return [p for p in d.iterdir() if p.is_dir() and not p.name.endswith(".partial")] if d.is_dir() else []


# kill point -> (reached?, extra convert options: one source per chunk gives several chunks on one worker)
POINTS = {
    "inside the only chunk": (
        lambda p: (
            (p / "chunks").is_dir() and any(q.name.endswith(".partial") for q in (p / "chunks").iterdir())
        ),
        [],
    ),
    "after 2 chunks": (lambda p: len(complete_chunks(p)) >= 2, ["--chunk-episodes", "1"]),
    "during aggregation": (lambda p: (p / "final").exists(), ["--chunk-episodes", "1"]),
}


@pytest.mark.parametrize("point", list(POINTS))
def test_sigkill_then_resume_gives_the_same_episodes(point, bags, reference, tmp_path):
    out = tmp_path / "ds"
    partial = tmp_path / "ds.partial"
    reached, extra = POINTS[point]
    cmd = [
        sys.executable,
        "-m",
        "gfvla_cli",
        "convert",
        "trials",
        str(bags),
        "--out",
        str(out),
        "--map",
        str(TOPIC_MAP),
        "--no-progress",
        *extra,
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    killed = False
    deadline = time.monotonic() + 240
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            if partial.exists() and reached(partial):
                os.kill(proc.pid, signal.SIGKILL)
                killed = True
                break
            time.sleep(0.005)
    finally:
        if proc.poll() is None and not killed:
            proc.kill()
        proc.wait(timeout=30)
    assert killed, f"the run ended (rc {proc.returncode}) before reaching {point!r}"
    assert not out.exists()
    with pytest.raises(Exception, match="--resume"):
        cli("convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--no-progress", *extra)
    _, rc = cli(
        "convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--resume", "--no-progress", *extra
    )
    assert rc == 0 and not partial.exists()
    assert episode_set(out) == reference
    assert len(reference) == 3  # one bag of four is broken and skipped, both times
