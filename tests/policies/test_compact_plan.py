"""The compact plan text: the same decisions as the plan's JSON, parsed back into the same Plan."""

from __future__ import annotations

import json

import pytest

from gfvla_data.errors import GfvlaError
from lerobot_policy_gfvla.compact_plan import to_compact, to_plan_dict
from lerobot_policy_gfvla.plan_targets import parse_plan, plan_target_text

ONE_BLOCK = {
    "schema": "gfvla.plan/1",
    "task": "Move the red block.",
    "final_analysis": "one hand",
    "steps": [
        {
            "node": "PickObjDual",
            "param": {"left": None, "right": "red_cube"},
            "reason": "MI 0.4",
            "verify": "held",
        },
        {
            "node": "PlaceObjDual",
            "param": {
                "left": None,
                "right": {
                    "object": "red_cube",
                    "target": None,
                    "pose": [0.08, 0.0961, 0.025, 0.0, -0.0, -0.0],
                },
            },
            "reason": "docked",
            "verify": "at goal",
        },
    ],
}
TOWER = {
    "schema": "gfvla.plan/1",
    "steps": [
        {
            "node": "PickObjDual",
            "param": {"left": "blue_cube", "right": "green_cube"},
            "reason": "",
            "verify": "",
        },
        {
            "node": "PlaceObjDual",
            "param": {
                "left": {
                    "object": "blue_cube",
                    "target": "red_cube",
                    "pose": [0.0, 0.12, 0.075, 0.0, 0.0, 0.1234],
                    "relative": {"to": "red_cube", "offset": [0.0, -0.001, 0.05, 0.0], "ref_yaw": -0.2},
                },
                "right": None,
            },
            "reason": "",
            "verify": "",
        },
    ],
}


def test_one_block_plan_is_short_and_parses_to_the_same_decisions():
    text = plan_target_text(ONE_BLOCK, "compact")
    assert text == "Pick R:red_cube;Place R:red_cube@0.08,0.096,0.025,0,0,0"
    core = json.loads(plan_target_text(ONE_BLOCK, "core"))
    assert len(text) * 4 < len(json.dumps(core, separators=(",", ":")))
    plan, err = parse_plan(text)
    assert err is None
    assert plan.step_keys() == [("PickObjDual", "right", "red_cube"), ("PlaceObjDual", "right", "red_cube")]
    assert plan.steps[1].param["right"]["pose"] == [0.08, 0.096, 0.025, 0.0, 0.0, 0.0]


def test_both_hands_targets_and_relative_placements_round_trip():
    text = to_compact(TOWER)
    d = to_plan_dict(text)
    assert d["steps"][0]["param"] == {"left": "blue_cube", "right": "green_cube"}
    left = d["steps"][1]["param"]["left"]
    assert left["target"] == "red_cube" and left["pose"][5] == 0.123
    assert left["relative"] == {"to": "red_cube", "offset": [0.0, -0.001, 0.05, 0.0], "ref_yaw": -0.2}
    assert d["steps"][1]["param"]["right"] is None
    assert to_compact(d) == text


@pytest.mark.parametrize(
    "text",
    [
        "",
        "Grab R:red_cube",
        "Pick",
        "Pick X:red_cube",
        "Pick R:red_cube R:blue",
        "Place R:red_cube@0,0,0",
        "Place R:red_cube@a,b,c,d,e,f",
        "Place R:red_cube",
        '{"schema": "gfvla.plan/1", "steps": [{"node": "PickObjDual"',
    ],
)
def test_a_text_off_the_grammar_does_not_parse(text):
    plan, err = parse_plan(text)
    assert plan is None and err


def test_an_unknown_node_has_no_compact_form():
    bad = {
        "schema": "gfvla.plan/1",
        "steps": [{"node": "Wave", "param": {"left": "x", "right": None}, "reason": "", "verify": ""}],
    }
    with pytest.raises(GfvlaError, match="plan_fields=core"):
        to_compact(bad)
