"""Fault injection: a conversion (several chunks, then their aggregation) is run many times with one fault at
a random write point: an exception from a library, ENOSPC, or SIGKILL. Every time: a non-zero exit with one
line that says to rerun with --resume (SIGKILL: killed), no good source reported as bad, and --resume ends
with exactly the episode set of an uninterrupted run."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from fixtures.faults import Injector
from fixtures.sources import TOPIC_MAP, episode_set, make_bags

pytestmark = [pytest.mark.timeout(600), pytest.mark.slow]
TESTS = Path(__file__).resolve().parents[1]  # tests/: where `fixtures` is importable
IN_PROCESS_RUNS = 10  # exceptions and ENOSPC: seconds each
SIGKILL_RUNS = 2  # a fresh interpreter each (LeRobot's import): the costly part


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = make_bags(tmp_path_factory.mktemp("bags"), n=4, broken=2)
    from fixtures.bagmaker import write_trial

    for i, p in enumerate(sorted(d.glob("*.mcap"))):
        if i != 2:
            write_trial(p, duration=1.0 + 0.2 * i)  # different content: the episode set tells them apart
    return d


def _argv(bags, out, *extra):
    return [
        "convert",
        "trials",
        str(bags),
        "--out",
        str(out),
        "--map",
        str(TOPIC_MAP),
        "--no-progress",
        "--chunk-episodes",
        "1",
        *extra,
    ]


def _main(argv) -> tuple[int, str]:
    from gfvla_cli.main import main

    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, err.getvalue()


@pytest.fixture(scope="module")
def reference(bags, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref"
    with Injector() as counter:
        rc, _ = _main(_argv(bags, out))
    assert rc == 0
    return episode_set(out), counter.calls


def _skipped_names(report: Path) -> list[str]:
    return [Path(s["source"]).name for s in json.loads(report.read_text())["skipped"]]


def _resume_and_check(bags, out, ref_set):
    rc, err = _main(_argv(bags, out, "--resume"))
    assert rc == 0, err
    assert episode_set(out) == ref_set
    assert _skipped_names(out.with_name(out.name + ".report.json")) == ["t2.mcap"]  # the broken bag only
    assert (
        not out.with_name(out.name + ".partial").exists() and not out.with_name(out.name + ".lock").exists()
    )


def _after_fault(out: Path):
    """What a stopped run may leave: no dataset, or a complete one; a report only beside a complete one, and
    no chunk manifest that lists a good source as skipped."""
    report = out.with_name(out.name + ".report.json")
    if report.exists():
        assert out.exists() and _skipped_names(report) == ["t2.mcap"]
    for m in (out.with_name(out.name + ".partial") / "chunks").glob("c*.json"):
        if m.name.endswith(".progress.json"):
            continue
        assert [Path(s["source"]).name for s in json.loads(m.read_text())["skipped"]] in ([], ["t2.mcap"])


def test_exceptions_and_disk_full_at_random_points(bags, reference, tmp_path):
    ref_set, calls = reference
    rng = np.random.default_rng(13)
    kinds = ["exception", "enospc"] * (IN_PROCESS_RUNS // 2)
    for run, kind in enumerate(kinds):
        at = int(rng.integers(1, calls + 1))
        out = tmp_path / f"ds{run}"
        with Injector(kind, at) as inj:
            rc, err = _main(_argv(bags, out))
        assert inj.fired, (kind, at)
        where = f"{kind} at call {at} ({inj.fired})"
        lines = [x for x in err.splitlines() if x.strip()]
        if rc == 0:  # a fault swallowed on purpose (an abort's cleanup) leaves a complete, correct run
            assert episode_set(out) == ref_set, where
            continue
        assert rc == 2, (where, err)
        assert len(lines) == 1 and "--resume" in lines[0], (where, err)
        if kind == "enospc":
            assert "no space left on device" in lines[0], (where, err)
        _after_fault(out)
        _resume_and_check(bags, out, ref_set)


def test_sigkill_at_random_points(bags, reference, tmp_path):
    ref_set, calls = reference
    rng = np.random.default_rng(7)
    for run in range(SIGKILL_RUNS):
        at = int(rng.integers(1, calls + 1))
        out = tmp_path / f"ds{run}"
        code = (
            "import sys; sys.path.insert(0, sys.argv[1]); from fixtures import faults; "
            "faults.install_from_env(); from gfvla_cli.main import main; sys.exit(main(sys.argv[2:]))"
        )
        env = {**os.environ, "GFVLA_TEST_FAULT": f"sigkill:{at}"}
        proc = subprocess.run(
            [sys.executable, "-c", code, str(TESTS), *_argv(bags, out)],
            env=env,
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert proc.returncode == -9, (at, proc.returncode, proc.stderr[-2000:])
        _after_fault(out)
        _resume_and_check(bags, out, ref_set)
