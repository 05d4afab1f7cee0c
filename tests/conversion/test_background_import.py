"""The writer's modules imported in a background thread while the pre-scan and the first source's reading run
(`background_import`): an import that fails tells the user in one line and leaves nothing behind, a failure of
the background thread alone changes nothing, and Ctrl-C during the import still says how to continue."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fixtures.sources import TOPIC_MAP, make_bags

pytestmark = pytest.mark.timeout(300)

# Runs `gfvla` with the import of torch (which LeRobot's dataset module needs) failing, in every thread or
# only in the background import's thread.
_BLOCKED_CLI = """
import importlib.abc, sys, threading
ONLY = sys.argv.pop(1)
class BlockTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] == "torch" and (ONLY == "all" or threading.current_thread().name == "gfvla-import"):
            raise ModuleNotFoundError("No module named 'torch'", name=name)
        return None
sys.meta_path.insert(0, BlockTorch())
from gfvla_cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def _convert(bags: Path, out: Path, blocked: str) -> subprocess.CompletedProcess:
    cmd = [
        sys.executable,
        "-c",
        _BLOCKED_CLI,
        blocked,
        "convert",
        "trials",
        str(bags),
        "--out",
        str(out),
        "--map",
        str(TOPIC_MAP),
        "--no-progress",
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=240)


def test_a_writer_that_cannot_be_imported_is_one_line_and_leaves_nothing(tmp_path):
    bags = make_bags(tmp_path / "bags", n=2, duration=1.0)
    out = tmp_path / "ds"
    r = _convert(bags, out, "all")
    assert r.returncode == 2, r.stderr[-2000:]
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1, r.stderr[-2000:]
    assert "dataset writer cannot be imported" in lines[0] and "No module named 'torch'" in lines[0]
    assert "skipped" not in r.stdout + r.stderr  # the installation's fault, never the sources'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bags"]  # no dataset, partial, report or lock


@pytest.mark.slow
def test_a_failed_background_import_changes_nothing(tmp_path):
    bags = make_bags(tmp_path / "bags", n=1, duration=1.0)
    out = tmp_path / "ds"
    r = _convert(bags, out, "background")
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "meta" / "info.json").is_file() and not out.with_name("ds.partial").exists()


@pytest.mark.slow
def test_ctrl_c_during_the_import_says_to_resume(tmp_path):
    bags = make_bags(tmp_path / "bags", n=2, duration=1.0)
    out = tmp_path / "ds"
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
    ]
    # SIGINT's default disposition, as a terminal gives it (see test_convert_diagnostics)
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    run_json = out.with_name("ds.partial") / "run.json"
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline and not run_json.exists():
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    os.kill(
        proc.pid, signal.SIGINT
    )  # planned; LeRobot's import (seconds in a fresh interpreter) is under way
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "--resume" in err.strip().splitlines()[-1]
    assert not out.exists()


def test_a_source_read_during_the_import_sees_no_half_imported_torch(tmp_path):
    # SciPy's rotation code (the trial reader's slerp) checks arrays against torch.Tensor once torch is in
    # sys.modules: reading while torch is half imported fails unless the read waits for it.
    bags = make_bags(tmp_path / "bags", n=1, duration=1.0)
    code = (
        "import sys\n"
        "from gfvla_conversion.write.background_import import start_writer_imports\n"
        "from gfvla_conversion.readers.timebase import RunTimeBase\n"
        "from gfvla_conversion.run.run_spec import ReaderOptions\n"
        "from gfvla_conversion.run.sources import read_source\n"
        "assert 'torch' not in sys.modules\n"
        "assert start_writer_imports() is not None\n"
        "episode = read_source('trials', sys.argv[1], ReaderOptions(topic_map=sys.argv[2]), RunTimeBase(30, "
        "30.0))\n"
        "assert episode.num_frames > 0 and 'torch' in sys.modules\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code, str(next(bags.glob("*.mcap"))), str(TOPIC_MAP)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert r.returncode == 0, r.stderr[-2000:]


_COLLECTIONS_DURING_THE_IMPORT = """
import gc, sys
from gfvla_conversion.write import background_import
if sys.argv[1] == "conversion-only":
    background_import.conversion_only_process()
frozen = gc.get_freeze_count()  # an interpreter may start with a few hundred
collections = []
gc.callbacks.append(lambda phase, info: phase == "start" and collections.append(info["generation"]))
thread = background_import.start_writer_imports()
thread.join()
gc.callbacks.clear()
print(len(collections), gc.isenabled(), gc.get_freeze_count() > frozen + 10000)
"""


@pytest.mark.parametrize(
    ("process", "expected"), [("conversion-only", "0 True True"), ("library", "True False")]
)
def test_the_collector_rests_during_the_import_of_a_conversion_only_process(process, expected):
    # A conversion-only process (the command) pauses the cyclic collector while the writer's modules are
    # imported and freezes what they created; a library user's process keeps its collector as it was.
    r = subprocess.run(
        [sys.executable, "-c", _COLLECTIONS_DURING_THE_IMPORT, process],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    count, rest = r.stdout.split(None, 1)
    if process == "library":
        assert int(count) > 10, r.stdout  # torch and LeRobot's modules make hundreds of collections
        assert rest.strip() == expected
    else:
        assert f"{count} {rest.strip()}" == expected
