"""From one converted human demo to robot execution: a simulated tower demo converted into an enriched dataset
(exact perception: its recorded tracks through the tracks back-end) has a plan with relative placements, which
the robot executes to success in the demo's own layout and in a new one; the reproduce stages score and tabulate it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import one_line_error

from fixtures.demos import converted_demo
from gfvla_data.errors import GfvlaError

TASK, SEED = "tower_square", 7


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return converted_demo(tmp_path_factory.mktemp("imitation"), TASK, SEED, width=96, height=72)


def test_engine_plan_places_relative_to_the_block_below():
    from gfvla_data.pipeline import analyze
    from gfvla_reproduce.synthetic import make_demo

    plan = analyze(make_demo("stacking", seed=0).tracks).plan
    place = next(s.param["right"] for s in plan.steps if s.node == "PlaceObjDual")
    assert place["object"] == "red_cube" and place["relative"]["to"] == "blue_cube"
    dx, dy, dz, _ = place["relative"]["offset"]
    assert abs(dx) < 0.01 and abs(dy) < 0.01 and abs(dz - 0.05) < 0.01  # on top: 5 cm above the cube's centre


@pytest.mark.slow
def test_converted_demo_is_re_executed_in_its_own_and_a_new_layout(dataset, capsys):
    from gfvla_cli.main import main as gfvla
    from lerobot_env_gfvla.imitation import read_demo_plan

    demo = read_demo_plan(dataset, 0)
    assert (demo.task, demo.seed) == (TASK, SEED)
    places = [
        s.param[side]
        for s in demo.plan.steps
        if s.node == "PlaceObjDual"
        for side in ("left", "right")
        if s.param[side]
    ]
    assert [p["object"] for p in places] == ["red_cube", "blue_cube", "green_cube"]
    assert "relative" not in places[0] and [p["relative"]["to"] for p in places[1:]] == [
        "red_cube",
        "blue_cube",
    ]
    assert gfvla(["sim", "imitate", str(dataset), "--episode", "0", "--task", TASK, "--seeds", "11"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["own_layout_success"] is True, out["failures"]
    assert out["new_layout_successes"] == [True] and out["ptr"] == 1.0, out["failures"]


@pytest.mark.slow
def test_imitate_lets_a_policy_checkpoint_drive_the_demos_plan(dataset, tmp_path, capsys):
    from test_skill_backends import _tiny_gfvla_checkpoint

    from gfvla_cli.main import main as gfvla

    ckpt = _tiny_gfvla_checkpoint(tmp_path / "ckpt", {"observation.state": ("STATE", (14,))})
    out = tmp_path / "runs.json"
    assert (
        gfvla(
            [
                "sim",
                "imitate",
                str(dataset),
                "--episode",
                "0",
                "--task",
                TASK,
                "--seeds",
                "11",
                "--skills",
                "policy",
                "--policy-path",
                str(ckpt),
                "--node-steps",
                "2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["new_layout_successes"] == [False]  # an untrained policy cannot pick in 2 steps
    runs = json.loads(out.read_text())["runs"]
    assert [r["skills"]["backend"] for r in runs] == ["policy", "policy"]  # own layout and the new one
    assert all(r["failed"]["reason"].startswith("policy gfvla did not reach") for r in runs)


def test_imitate_user_errors_are_one_line(dataset, tmp_path):
    from lerobot_env_gfvla.imitation import imitate, read_demo_plan

    one_line_error(GfvlaError, lambda: read_demo_plan(dataset, 5), "no episode 5", "[0]")
    one_line_error(GfvlaError, lambda: read_demo_plan(tmp_path, 0), "not a LeRobot dataset root")
    one_line_error(
        GfvlaError,
        lambda: imitate(read_demo_plan(dataset, 0), "letter_L", []),
        "recorded in task",
        "--task tower_square",
    )


@pytest.mark.slow
def test_reproduce_stages_score_execute_and_tabulate(dataset, tmp_path):
    from dataclasses import replace

    from gfvla_reproduce.figures import execution_figure, exp1_figure
    from gfvla_reproduce.run import execute_demos, object_list_plan, score
    from gfvla_reproduce.study import QUICK
    from gfvla_reproduce.tables import report
    from lerobot_env_gfvla.imitation import read_demo_plan

    rows = score(dataset)
    assert len(rows) == 1 and (rows[0]["task"], rows[0]["seed"]) == (TASK, SEED) and rows[0]["pc"] == 1.0
    assert 0.9 < rows[0]["gra"] <= 1.0 and 0.0 <= rows[0]["tsa"] <= 1.0 and rows[0]["detection_rate"] == 1.0
    # No graph: alphabetical order (blue, green, red) builds the tower upside down, without relations.
    nog = object_list_plan(read_demo_plan(dataset, 0).plan)
    assert [s.param["left"] or s.param["right"] for s in nog.steps if s.node == "PickObjDual"] == [
        "blue_cube",
        "green_cube",
        "red_cube",
    ]
    assert all(
        "relative" not in (s.param["left"] or s.param["right"]) for s in nog.steps if s.node == "PlaceObjDual"
    )
    study = replace(QUICK, tasks=(TASK,), new_layouts=1, ablations=False)
    ex = execute_demos(dataset, study)
    assert ex[TASK]["own"]["tsr"] == 1.0 and len(ex[TASK]["runs"]) == 2
    results = {
        "schema": "gfvla.reproduce/1",
        "study": study.to_dict(),
        "scores": rows,
        "executions": ex,
        "literal": None,
        "timings": {"total_s": 1.0},
    }
    text = report(results)
    assert "| `tower_square` | success |" in text and "0.88-0.92" in text and "| **all** | 1 |" in text
    exp1_figure(results, tmp_path / "a.png")
    execution_figure(results, tmp_path / "b.png")
    assert (tmp_path / "a.png").stat().st_size > 5000 and (tmp_path / "b.png").stat().st_size > 5000


def test_reproduce_user_errors_are_one_line(tmp_path, capsys):
    from gfvla_cli.main import main as gfvla

    assert gfvla(["reproduce", "--out", str(tmp_path), "--quick"]) == 2
    assert "already exists" in capsys.readouterr().err
    for bad, needle in (
        (["--tasks", "letter_Q"], "unknown task"),
        (["--tasks", "single_hand_move"], "not in the paper"),
        (["--new-layouts", "-1"], "--new-layouts -1"),
    ):
        assert gfvla(["reproduce", "--out", str(tmp_path / "new"), "--quick", *bad]) == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "new").exists() and not list(tmp_path.glob(".*partial"))
