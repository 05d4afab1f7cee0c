"""Plans executed as behaviour trees in the block world: hand-written plans succeed, a wrong target fails with
the node and the reason, relative placements transfer to a layout where the reference stands elsewhere, dual
steps move both arms at once, and plan errors are one line."""

from __future__ import annotations

import json

import pytest
from conftest import one_line_error

from gfvla_data.errors import GfvlaError
from gfvla_data.plan import Plan


def _pick(side: str, obj: str) -> dict:
    other = "right" if side == "left" else "left"
    return {
        "node": "PickObjDual",
        "param": {side: obj, other: None},
        "reason": "hand-written",
        "verify": f"{obj} is held",
    }


def _place(side: str, obj: str, pose=None, relative=None) -> dict:
    other = "right" if side == "left" else "left"
    value = {"object": obj, "target": None if relative is None else relative["to"], "pose": pose}
    if relative is not None:
        value["relative"] = relative
    return {
        "node": "PlaceObjDual",
        "param": {side: value, other: None},
        "reason": "hand-written",
        "verify": f"{obj} rests at its goal",
    }


def _plan(steps: list[dict], task: str = "") -> Plan:
    return Plan.from_dict({"schema": "gfvla.plan/1", "task": task, "steps": steps, "final_analysis": ""})


def _ground_truth_plan(task: str, seed: int) -> Plan:
    from lerobot_env_gfvla.plan import make_plan, plan_json
    from lerobot_env_gfvla.tasks import make_layout

    layout = make_layout(task, seed)
    return Plan.from_dict(plan_json(layout, make_plan(layout)))


# A tower written by hand: the first cube at a table pose, each next one 5 cm above the one below it.
TOWER = [
    _pick("right", "red_cube"),
    _place("right", "red_cube", pose=[0.0, 0.12, 0.025, 0, 0, 0]),
    _pick("left", "blue_cube"),
    _place("left", "blue_cube", relative={"to": "red_cube", "offset": [0, 0, 0.05, 0], "ref_yaw": 0.0}),
    _pick("right", "green_cube"),
    _place("right", "green_cube", relative={"to": "blue_cube", "offset": [0, 0, 0.05, 0], "ref_yaw": 0.0}),
]


@pytest.mark.slow
def test_hand_written_plan_executes_to_success():
    from lerobot_env_gfvla.execution import execute_plan

    run = execute_plan(_plan(TOWER, "tower_square"), "tower_square", seed=4)
    assert run.success and run.tree_status == "success" and run.failed is None
    assert [n["status"] for n in run.nodes] == ["success"] * 6
    assert all(n["attempts"] == 1 for n in run.nodes)
    assert run.gsr == 1.0 and run.psr == 1.0
    assert all(p["ok"] and p["pos_err_m"] < 0.01 for p in run.pose_error_6d)
    assert run.cross_hand["decisions"] == 3 and run.cross_hand["human_concordance_reward"] is not None


def test_wrong_target_fails_with_the_node_and_the_reason():
    from lerobot_env_gfvla.execution import execute_plan
    from lerobot_env_gfvla.tasks import make_layout

    # The long block is sent to where the cube stands: it ends on top of the cube, 5 cm above its goal, twice.
    cube = next(p for p in make_layout("spatial_next_to", 0).placements if p.block.id == "red_cube")
    steps = [
        _pick("left", "blue_cuboid"),
        _place("left", "blue_cuboid", pose=[*cube.pos[:2], 0.025, 0, 0, 0]),
    ]
    run = execute_plan(_plan(steps), "spatial_next_to", seed=0)
    assert not run.success and run.tree_status == "failure"
    f = run.failed
    assert (f["step"], f["node"], f["object"], f["attempts"]) == (1, "PlaceObjDual", "blue_cuboid", 2)
    assert "cm from its goal" in f["reason"] and "blue_cuboid at (" in f["reason"]
    assert run.nodes[0]["status"] == "success"


@pytest.mark.slow
@pytest.mark.parametrize("task,source,target", [("spatial_next_to", 0, 1), ("relative_above", 150, 1002)])
def test_relative_placements_transfer_to_a_shifted_layout(task, source, target):
    """The reference cube stands elsewhere in every seed (in relative_above 150 -> 1002 it is also turned by
    more than 45 deg, past the cube's own symmetry): the plan recorded in one seed succeeds in the other
    through its relative placement and fails there with the absolute pose only."""
    import numpy as np

    from lerobot_env_gfvla.execution import ExecutionOptions, execute_plan
    from lerobot_env_gfvla.tasks import make_layout

    a, b = (
        next(p for p in make_layout(task, s).placements if p.block.id == "red_cube") for s in (source, target)
    )
    assert abs(a.pos[0] - b.pos[0]) + abs(a.pos[1] - b.pos[1]) > 0.05  # the layouts really differ
    if task == "relative_above":
        assert abs(np.degrees(a.rpy[2] - b.rpy[2])) > 45
    plan = _ground_truth_plan(task, source)
    relative = execute_plan(plan, task, seed=target)
    absolute = execute_plan(plan, task, seed=target, options=ExecutionOptions(placement="absolute"))
    assert relative.success, relative.failed
    assert not absolute.success


@pytest.mark.slow
def test_dual_steps_move_both_arms_at_once():
    """letter_M: the two outer cuboids in one dual step (both arms), then the two inner ones one by one."""
    from lerobot_env_gfvla.execution import ExecutionOptions, execute_plan

    gt = _ground_truth_plan("letter_M", 0)
    place = {
        s.param[side]["object"]: s.param[side]
        for s in gt.steps
        if s.node == "PlaceObjDual"
        for side in ("left", "right")
        if s.param[side]
    }
    outer_left, inner_left, inner_right, outer_right = list(place)  # slot order: x = -0.13, -0.05, 0.05, 0.13
    for k in place:
        place[k] = {**place[k], "target": None}
        place[k].pop("relative", None)
    dual = [
        {
            "node": "PickObjDual",
            "param": {"left": outer_left, "right": outer_right},
            "reason": "",
            "verify": "",
        },
        {
            "node": "PlaceObjDual",
            "param": {"left": place[outer_left], "right": place[outer_right]},
            "reason": "",
            "verify": "",
        },
    ]
    singles = [
        _pick("left", inner_left),
        {**_place("left", inner_left), "param": {"left": place[inner_left], "right": None}},
        _pick("right", inner_right),
        {**_place("right", inner_right), "param": {"left": None, "right": place[inner_right]}},
    ]
    run = execute_plan(_plan(dual + singles), "letter_M", seed=0, options=ExecutionOptions(arm_choice="plan"))
    assert run.success, run.failed
    assert [n["arm"] for n in run.nodes[:4]] == ["left", "right", "left", "right"]
    assert run.both_arms_moving_steps >= 20  # the dual pick and place: both arms' commands change together
    # The sequential part never moves both arms in one step, so all of that came from the dual steps.
    seq = execute_plan(
        _plan([_pick("left", inner_left)]), "letter_M", seed=0, options=ExecutionOptions(arm_choice="plan")
    )
    assert seq.both_arms_moving_steps == 0


def test_plan_errors_are_one_line():
    from lerobot_env_gfvla.execution import execute_plan

    one_line_error(
        GfvlaError,
        lambda: execute_plan(_plan([_pick("left", "purple_cube")]), "tower_square", 0),
        "plan step 0",
        "purple_cube",
        "not in this scene",
    )
    one_line_error(
        GfvlaError,
        lambda: execute_plan(
            _plan([_place("left", "red_cube", pose=[0, 0.1, 0.025, 0, 0, 0])]), "tower_square", 0
        ),
        "no earlier PickObjDual",
    )
    both = [
        {
            "node": "PickObjDual",
            "param": {"left": "red_cube", "right": "red_cube"},
            "reason": "",
            "verify": "",
        }
    ]
    one_line_error(GfvlaError, lambda: execute_plan(_plan(both), "tower_square", 0), "both arms hold")
    bad_rel = [
        _pick("left", "red_cube"),
        _place("left", "red_cube", relative={"to": "red_cube", "offset": [0, 0]}),
    ]
    one_line_error(GfvlaError, lambda: execute_plan(_plan(bad_rel), "tower_square", 0), "offset")


def test_execute_plan_cli_one_json_line_and_user_errors(tmp_path, capsys):
    from gfvla_cli.main import main as gfvla

    plan = tmp_path / "plan.json"
    plan.write_text(
        json.dumps(
            _plan(
                [_pick("right", "red_cube"), _place("right", "red_cube", pose=[0.08, 0.1, 0.025, 0, 0, 0])]
            ).to_dict()
        )
    )
    video = tmp_path / "run.mp4"
    assert (
        gfvla(
            [
                "sim",
                "execute-plan",
                str(plan),
                "--task",
                "single_hand_move",
                "--seed",
                "2",
                "--video",
                str(video),
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["success"] is True and out["gsr"] == 1.0 and out["psr"] == 1.0 and len(out["nodes"]) == 2
    assert {"time_s", "pose_error_6d", "failed", "cross_hand"} <= set(out)
    assert video.stat().st_size > 1000 and not list(tmp_path.glob(".*partial*"))
    assert gfvla(["sim", "execute-plan", str(plan), "--task", "single_hand_move", "--video", str(video)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert gfvla(["sim", "execute-plan", str(tmp_path / "none.json"), "--task", "single_hand_move"]) == 2
    assert gfvla(["sim", "execute-plan", str(plan), "--task", "letter_Q"]) == 2
    assert "unknown task" in capsys.readouterr().err
