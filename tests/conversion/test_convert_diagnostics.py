"""What a conversion tells its user: entities found on too few frames (console and report), after Ctrl-C how
to continue, and nothing of the libraries' own progress bars or encoder statistics."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from fixtures.cli import cli
from fixtures.sources import TOPIC_MAP, make_bags
from gfvla_conversion.run.detection_report import LOW_DETECTION, low_detection, warning_lines

pytestmark = pytest.mark.timeout(300)


def test_low_detection_rows_and_lines():
    rows = low_detection(
        [
            {"index": 1, "source": "b.mcap", "detection_rate": {"hand": 1.0, "block": 0.48}},
            {"index": 0, "source": "a.mcap", "detection_rate": {"block": 0.0, "cube": LOW_DETECTION}},
        ]
    )
    assert [(r["source"], r["entity"]) for r in rows] == [("a.mcap", "block"), ("b.mcap", "block")]
    lines = warning_lines(rows)
    assert lines[1].startswith("warning: b.mcap: block found on 48 % of frames") and all(
        "\n" not in x for x in lines
    )


def test_a_block_lost_for_a_while_is_warned_about(tmp_path, capsys):
    bags = make_bags(tmp_path / "bags", n=1, duration=2.0)  # the cell loses block_b from 0.8 to 1.2 s
    out = tmp_path / "ds"
    cli("convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--no-progress")
    captured = capsys.readouterr()
    rep = json.loads(out.with_name("ds.report.json").read_text())
    [row] = rep["low_detection"]
    assert row["entity"] == "block_b" and 0.6 < row["rate"] < LOW_DETECTION
    assert "low detection" in captured.out
    assert any(x.startswith("warning:") and "block_b found on" in x for x in captured.err.splitlines())


@pytest.mark.slow
def test_the_console_shows_no_library_progress_bars_or_encoder_statistics(tmp_path):
    bags = make_bags(tmp_path / "bags", n=2, duration=1.0)
    out = tmp_path / "ds"
    env = {k: v for k, v in os.environ.items() if k != "HF_DATASETS_DISABLE_PROGRESS_BARS"}
    # two chunks, so LeRobot's aggregate_datasets (and its own progress bars) runs too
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
        "--chunk-episodes",
        "1",
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    for noise in ("Map:", "examples/s", "libx264", "kb/s", "Copy data and videos", "Validate all meta data"):
        assert noise not in r.stderr and noise not in r.stdout, (noise, r.stderr[-2000:])


@pytest.mark.slow
def test_ctrl_c_says_to_resume(tmp_path):
    bags = make_bags(tmp_path / "bags", n=6, duration=1.0)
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
        "--chunk-episodes",
        "1",
    ]
    # A shell without job control starts background jobs with SIGINT ignored, and an ignored signal stays
    # ignored across exec (Python then installs no KeyboardInterrupt handler): give the command Ctrl-C as a
    # terminal would.
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    chunks = out.with_name("ds.partial") / "chunks"
    deadline = time.monotonic() + 240
    while proc.poll() is None and time.monotonic() < deadline:
        if chunks.is_dir() and any(p.name.endswith(".json") for p in chunks.iterdir()):
            os.kill(proc.pid, signal.SIGINT)
            break
        time.sleep(0.01)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "--resume" in err.strip().splitlines()[-1]
