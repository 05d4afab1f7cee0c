"""`--workers N` on this machine: rank 0 converts in the `gfvla convert` process, ranks 1.. in one child
process (datatrove's LocalPipelineExecutor: in the child for 2 workers, on a pool for more). The same episodes
in the same order whatever N; a child rank's source error stops a fail-mode run with that source's one-line
message and nothing written; a SIGKILLed parent takes its child with it (nobody keeps writing into <out>.partial)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fixtures.cli import cli
from fixtures.sources import TOPIC_MAP, episode_set, make_bags
from gfvla_conversion.readers.timebase import RunTimeBase
from gfvla_conversion.run.run_spec import ReaderOptions
from gfvla_data.errors import GfvlaError

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]


def _nan_at_50(k, t, msg):
    if k == 50:
        msg["pose"]["position"]["x"] = math.nan
    return t, msg


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """t0..t3; t1 has a NaN pose, which the pre-scan does not read: it fails inside a conversion rank."""
    from fixtures.bagmaker import edit, write_trial

    d = make_bags(tmp_path_factory.mktemp("bags"), n=4, duration=1.0)
    for i in (0, 2, 3):  # different content per bag: the episode set tells them apart
        write_trial(d / f"t{i}.mcap", duration=1.0 + 0.2 * i)
    write_trial(d / "t1.mcap", duration=1.0, mutate=edit("/left_arm/ee_pose", _nan_at_50))
    from gfvla_conversion.run.sources import probe_source

    reader = ReaderOptions(topic_map=str(TOPIC_MAP))
    probe_source("trials", d / "t1.mcap", reader, RunTimeBase(30, 30.0), want_cameras=True)  # passes the scan
    return d


@pytest.fixture(scope="module")
def one_worker(bags, tmp_path_factory):
    out = tmp_path_factory.mktemp("w1") / "ds"
    cli("convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--no-progress")
    return episode_set(out)


@pytest.mark.parametrize("workers", [2, 3])
def test_workers_give_the_episodes_of_one_worker(workers, bags, one_worker, tmp_path):
    out = tmp_path / "ds"
    _, rc = cli(
        "convert",
        "trials",
        bags,
        "--out",
        out,
        "--map",
        TOPIC_MAP,
        "--workers",
        str(workers),
        "--chunk-episodes",
        "1",
        "--no-progress",
    )
    assert rc == 0 and not out.with_name("ds.partial").exists()  # logs and chunks removed: the run cleaned up
    assert episode_set(out) == one_worker and len(one_worker) == 3


@pytest.mark.parametrize("order,rank", [(("t0", "t1", "t2", "t3"), 1), (("t1", "t0"), 0)])
def test_a_rank_error_stops_a_fail_run(order, rank, bags, tmp_path):
    """One bag per chunk, chunk c on rank c % 2: t1 (NaN pose) on the child's rank 1, or on this process's
    rank 0 (the child is then killed). Either way: t1's one-line error, nothing written, no process left behind."""
    import multiprocessing as mp

    out = tmp_path / "f"
    with pytest.raises(GfvlaError, match=r"t1\.mcap: .*NaN"):
        cli(
            "convert",
            "trials",
            *[bags / f"{b}.mcap" for b in order],
            "--out",
            out,
            "--map",
            TOPIC_MAP,
            "--workers",
            "2",
            "--chunk-episodes",
            "1",
            "--on-error",
            "fail",
            "--no-progress",
        )
    assert order.index("t1") % 2 == rank
    assert not out.exists() and not out.with_name("f.partial").exists()
    assert mp.active_children() == []


def _stat(pid: int | str) -> tuple[str, int] | None:
    """(state, parent pid) of a process from /proc/<pid>/stat (Linux), None when it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
    return fields[0], int(fields[1])


def _alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != "Z"


def _children(pid: int) -> list[int]:
    """Live processes whose parent is `pid`."""
    return [
        int(p.name)
        for p in Path("/proc").iterdir()
        if p.name.isdigit() and (st := _stat(p.name)) is not None and st[1] == pid and st[0] != "Z"
    ]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG and /proc are Linux")
def test_sigkilled_parent_takes_its_workers_along(bags, one_worker, tmp_path):
    out, partial = tmp_path / "ds", tmp_path / "ds.partial"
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
        "--workers",
        "3",
        "--chunk-episodes",
        "1",
        "--no-progress",
    ]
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
            if (
                chunks.is_dir()
                and any(p.name.endswith(".partial") for p in chunks.iterdir())
                and len(workers) >= 3
            ):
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
    _, rc = cli(
        "convert",
        "trials",
        bags,
        "--out",
        out,
        "--map",
        TOPIC_MAP,
        "--workers",
        "3",
        "--chunk-episodes",
        "1",
        "--resume",
        "--no-progress",
    )
    assert rc == 0 and episode_set(out) == one_worker
