"""recipes/gfvla_single_hand_move.sh with CONTINUE_TIMES_gfvla: the run is resumed (not started over) to twice its
steps, evaluated again, and both rows reach the summary, with the wall time counted from the run's start; TRAIN_SEED
reaches lerobot-train. Tiny knobs: 2 recorded trials, 4 steps of a small GF-VLA, one evaluation episode."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


def test_a_run_resumed_to_twice_its_steps_is_evaluated_and_tabled(tmp_path):
    work = tmp_path / "work"
    env = {
        **os.environ,
        "PY": sys.executable,
        "TASK": "single_hand_move",
        "EPISODES": "2",
        "RUNS": "gfvla",
        "STEPS_gfvla": "4",
        "CONTINUE_TIMES_gfvla": "2",
        "TRAIN_SEED": "3",
        "EVAL_EPISODES": "1",
        "CPU": "",
        "GFVLA_FLAGS": "--policy.hidden_size=32 --policy.num_hidden_layers=1 --policy.num_attention_heads=2 "
        "--policy.intermediate_size=64",
        "HF_HUB_OFFLINE": "1",
        "OMP_NUM_THREADS": "1",
    }
    r = subprocess.run(
        ["bash", str(ROOT / "recipes" / "gfvla_single_hand_move.sh"), str(work)],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=540,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert sorted(p.name for p in (work / "gfvla" / "checkpoints").iterdir()) == ["000004", "000008", "last"]
    assert "Resuming data order" in (work / "train_gfvla_8_steps.log").read_text()
    config = work / "gfvla" / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    assert json.loads(config.read_text())["seed"] == 3  # TRAIN_SEED reaches lerobot-train
    assert (work / "eval_gfvla.json").is_file() and (work / "eval_gfvla_8_steps.json").is_file()
    rows = [ln for ln in (work / "summary.md").read_text().splitlines() if ln.startswith("| gfvla")]
    assert [ln.split("|")[1:3] for ln in rows] == [[" gfvla ", " 4 "], [" gfvla_8_steps ", " 8 "]]
    first, resumed = (int((work / f"train_{n}.seconds").read_text()) for n in ("gfvla", "gfvla_8_steps"))
    assert resumed >= first
    assert (work / "success.png").stat().st_size > 0
