"""recipes/train_budget.py: the step count that fits a wall-time budget, from lerobot-train's own log lines, and the
results table from gfvla sim eval-policy's JSON."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("train_budget", ROOT / "recipes" / "train_budget.py")
train_budget = importlib.util.module_from_spec(spec)
sys.modules["train_budget"] = train_budget  # dataclasses look their module up there
spec.loader.exec_module(train_budget)

LOG = """Training:   0%|          | 0/300 [00:00<?, ?step/s]
INFO 2026-01-05 10:00:00 ot_train.py:641 step:100 smpl:800 ep:17 epch:0.17 loss:1.0 updt_s:0.05 data_s:0.02
INFO 2026-01-05 10:00:25 ot_train.py:641 step:200 smpl:2K ep:34 epch:0.35 loss:0.5 updt_s:0.05 data_s:0.02
INFO 2026-01-05 10:00:50 ot_train.py:641 step:300 smpl:2K ep:51 epch:0.52 loss:0.4 updt_s:0.05 data_s:0.02
"""


def test_steps_come_from_the_logged_wall_time_not_from_updt_and_data_seconds():
    assert train_budget.seconds_per_step(LOG) == pytest.approx(
        0.25
    )  # 200 steps in 50 s (updt+data says 0.07)
    assert train_budget.steps_for(LOG, 20) == 4800
    with pytest.raises(SystemExit, match="step 100 and step 300"):
        train_budget.seconds_per_step(LOG.replace("step:300", "step:299"))


def test_summary_has_one_row_per_run_with_its_interval(tmp_path):
    runs = [
        {"seed": 1000 + i, "success": i < 9, "pose_error_6d": [{"object": "red_cube", "ok": i < 9}]}
        for i in range(10)
    ]
    result = {
        "episodes": 10,
        "runs": runs,
        "success_ci95": [0.596, 0.982],
        "gsr": 0.9,
        "psr": 1.0,
        "pose_error_6d": {"pos_m_mean": 0.012, "pos_m_median": 0.005, "rot_deg_mean": None},
        "plan_info": {"generated": 10, "parse_failures": 1},
    }
    (tmp_path / "eval_gfvla.json").write_text(json.dumps(result))
    (tmp_path / "steps_gfvla").write_text("7500\n")
    (tmp_path / "train_gfvla.seconds").write_text("1050\n")
    table = train_budget.summary(tmp_path, ["gfvla"]).splitlines()
    assert len(table) == 3
    assert (
        table[2]
        == "| gfvla | 7500 | 17.5 min | 9/10 | 59.6 % to 98.2 % | 90 % | 100 % | 12 / 5.0 mm | 9 of 10 | 1 of 10 |"
    )


def _entry(task: str, tsr: float, **extra) -> dict:
    return {
        "task": task,
        "steps": 1000,
        "training_minutes": 10.0,
        "tsr": tsr,
        "tsr_ci95": [tsr / 2, min(1.0, tsr + 0.1)],
        "blocks_in_slot": 30,
        "blocks": 60,
        "episodes": [{}] * 20,
        **extra,
    }


def test_the_results_picture_draws_every_run_of_one_task_and_marks_the_baselines(tmp_path):
    results = {
        "machine": "a machine",
        "runs": [_entry("letter_L", 0.8, action_plan="steps"), _entry("tower_square", 0.9)],
        "ablations": [_entry("letter_L", 0.5, ablation="use_graph=false", resumed=True)],
        "training_seeds": [_entry("letter_L", 0.6, action_plan="steps", train_seed=1)],
        "baselines": [
            _entry("letter_L", 0.0, policy="act (LeRobot's; raw)", statistics="raw", learning_rate=1e-5)
        ],
    }
    bars = train_budget.bars_of_results(results, "letter_L")
    assert [b.label.splitlines()[0] for b in bars] == [
        "GF-VLA, node tokens",
        "GF-VLA, node tokens, training seed 1",
        "LeRobot's ACT, raw statistics, lr 1e-5",
        "GF-VLA use_graph=false, resumed",
    ]
    assert [b.ours for b in bars] == [True, True, False, True]
    assert [b.success for b in bars] == [0.8, 0.6, 0.0, 0.5] and bars[0].in_slot == 0.5
    path = tmp_path / "results.json"
    path.write_text(json.dumps(results))
    assert train_budget.main(["plot-results", str(path), "letter_L", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(SystemExit, match="no run of task 'letter_M'"):
        train_budget.bars_of_results(results, "letter_M")
    with pytest.raises(SystemExit, match="missing.json: not a readable results JSON"):
        train_budget.main(
            ["plot-results", str(tmp_path / "missing.json"), "letter_L", str(tmp_path / "q.png")]
        )
    assert not (tmp_path / "q.png").exists()
