"""`--workers N` on this machine: rank 0 converts in the `gfvla convert` process, ranks 1.. in one child process
(datatrove's LocalPipelineExecutor: in the child for 2 workers, on a pool for more). The same episodes in the same
order whatever N; a child rank's source error stops a fail-mode run with that source's one-line message and
nothing written; a SIGKILLed parent takes its child with it (nobody keeps writing into <out>.partial)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gfvla_data.errors import GfvlaError
from test_convert_pipeline import cli
from test_convert_sources import TOPIC_MAP, episode_set, make_bags

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = make_bags(tmp_path_factory.mktemp("bags"), n=4, duration=1.0, broken=1)
    from test_trials_bagmaker import write_trial

    for i in (0, 2, 3):  # different content per bag: the episode set tells them apart
        write_trial(d / f"t{i}.mcap", duration=1.0 + 0.2 * i)
    return d


@pytest.fixture(scope="module")
def one_worker(bags, tmp_path_factory):
    out = tmp_path_factory.mktemp("w1") / "ds"
    cli("convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--no-progress")
    return episode_set(out)


@pytest.mark.parametrize("workers", [2, 3])
def test_workers_give_the_episodes_of_one_worker(workers, bags, one_worker, tmp_path):
    out = tmp_path / "ds"
    _, rc = cli("convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--workers", str(workers),
                "--chunk-episodes", "1", "--no-progress")
    assert rc == 0 and not out.with_name("ds.partial").exists()
    assert episode_set(out) == one_worker and len(one_worker) == 3
    logs = out.with_name("ds.partial")  # removed with the partial directory: the run cleaned up after itself
    assert not logs.exists()


def test_a_child_rank_error_stops_a_fail_run(bags, tmp_path):
    # 4 chunks of one bag on 2 ranks: rank 1 (the child) gets t1.mcap, the broken one
    out = tmp_path / "f"
    with pytest.raises(GfvlaError, match=r"t1\.mcap: .*truncated"):
        cli("convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--workers", "2", "--chunk-episodes", "1",
            "--on-error", "fail", "--no-progress")
    assert not out.exists() and not out.with_name("f.partial").exists()


def _children(pid: int) -> list[int]:
    """Live processes whose parent is `pid` (Linux /proc)."""
    out = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            stat = (p / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(p.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2:].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG and /proc are Linux")
def test_sigkilled_parent_takes_its_workers_along(bags, one_worker, tmp_path):
    out, partial = tmp_path / "ds", tmp_path / "ds.partial"
    cmd = [sys.executable, "-m", "gfvla_data.cli", "convert", "trials", str(bags), "--out", str(out),
           "--map", str(TOPIC_MAP), "--workers", "3", "--chunk-episodes", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: set[int] = set()
    deadline = time.monotonic() + 240
    try:
        # kill once a chunk is being written: the child (ranks 1, 2) and its pool are converting by then
        while proc.poll() is None and time.monotonic() < deadline:
            kids = _children(proc.pid)
            workers |= set(kids)
            for k in kids:
                workers |= set(_children(k))
            chunks = partial / "chunks"
            if chunks.is_dir() and any(p.name.endswith(".partial") for p in chunks.iterdir()) and len(workers) >= 3:
                os.kill(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.01)
    finally:
        if proc.poll() is None and proc.returncode is None:
            proc.kill()
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the run ended before a chunk was being written"
    gone_by = time.monotonic() + 20
    while any(_alive(w) for w in workers) and time.monotonic() < gone_by:
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers), "a conversion worker outlived its SIGKILLed parent"
    _, rc = cli("convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--workers", "3",
                "--chunk-episodes", "1", "--resume", "--no-progress")
    assert rc == 0 and episode_set(out) == one_worker
