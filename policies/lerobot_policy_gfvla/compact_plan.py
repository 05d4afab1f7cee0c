"""The plan's decisions in a compact text the plan head writes in a fifth of the bytes of its JSON.

The plan head is a byte-level LM, so every byte of the plan is one token the head must generate and one position
the action head must attend to. The `core` JSON of a one-block plan is about 280 bytes, mostly keys and nulls;
this form keeps exactly the same decisions (node, hand, object, target, pose, relative placement) in about 55:

    Pick R:red_cube;Place R:red_cube@0.08,0.096,0.025,0,0,0
    Pick L:blue_cube R:green_cube;Place L:blue_cube>red_cube@0,0.12,0.075,0,0,0.1~red_cube:0,0,0.05,0:0.1 R:...

Grammar: steps joined by `;`; a step is its node (`Pick` = PickObjDual, `Place` = PlaceObjDual) and one part per
filled hand (`L:` / `R:`, a hand left out is null). A Pick part is the object; a Place part is
`object[>target]@x,y,z,roll,pitch,yaw[~to:dx,dy,dz,dyaw:ref_yaw]`. Numbers have at most 3 decimals (1 mm,
1 mrad). `to_plan_dict` gives the gfvla.plan/1 dict with empty `reason` and `verify`, as `core` does, so the same
`Plan.from_dict` checks both forms.
"""

from __future__ import annotations

import re

from gfvla_data.errors import GfvlaError
from gfvla_data.plan import PLAN_SCHEMA

NODE_WORDS = {"PickObjDual": "Pick", "PlaceObjDual": "Place"}
WORD_NODES = {v: k for k, v in NODE_WORDS.items()}
SIDE_WORDS = {"left": "L", "right": "R"}
WORD_SIDES = {v: k for k, v in SIDE_WORDS.items()}
_NAME = r"[A-Za-z0-9_.\-]+"
_PLACE = re.compile(
    rf"^(?P<obj>{_NAME})(?:>(?P<target>{_NAME}))?@(?P<pose>[^~]+)"
    rf"(?:~(?P<to>{_NAME}):(?P<offset>[^:]+):(?P<ref_yaw>[^:]+))?$"
)


def _num(v: float) -> str:
    text = f"{float(v):.3f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _nums(values, n: int, where: str) -> list[float]:
    parts = values.split(",")
    if len(parts) != n:
        raise GfvlaError(f"{where}: expected {n} numbers, got {values!r}")
    try:
        return [float(p) for p in parts]
    except ValueError:
        raise GfvlaError(f"{where}: not numbers: {values!r}") from None


def to_compact(plan: dict) -> str:
    """The compact text of a gfvla.plan/1 dict (its decisions only)."""
    steps = []
    for s in plan["steps"]:
        word = NODE_WORDS.get(s["node"])
        if word is None:
            raise GfvlaError(f"plan node {s['node']!r} has no compact form; use --policy.plan_fields=core")
        parts = [word]
        for side, letter in SIDE_WORDS.items():
            v = s["param"].get(side)
            if v is None:
                continue
            if isinstance(v, str):
                parts.append(f"{letter}:{v}")
                continue
            text = v["object"] + (f">{v['target']}" if v.get("target") else "")
            text += "@" + ",".join(_num(x) for x in v["pose"])
            rel = v.get("relative")
            if rel:
                text += (
                    f"~{rel['to']}:" + ",".join(_num(x) for x in rel["offset"]) + f":{_num(rel['ref_yaw'])}"
                )
            parts.append(f"{letter}:{text}")
        steps.append(" ".join(parts))
    return ";".join(steps)


def to_plan_dict(text: str, where: str = "compact plan") -> dict:
    """The gfvla.plan/1 dict of a compact text; anything that does not follow the grammar is a GfvlaError."""
    if not text:
        raise GfvlaError(f"{where}: empty")
    steps = []
    for i, step in enumerate(text.split(";")):
        w = f"{where} step {i}"
        word, *parts = step.split(" ")
        node = WORD_NODES.get(word)
        if node is None:
            raise GfvlaError(f"{w}: node {word!r} is not one of {sorted(WORD_NODES)}")
        param: dict = {"left": None, "right": None}
        for part in parts:
            letter, sep, value = part.partition(":")
            side = WORD_SIDES.get(letter)
            if side is None or not sep or not value or param[side] is not None:
                raise GfvlaError(f"{w}: hand part {part!r} is not L:... or R:... (once each)")
            if node == "PickObjDual":
                if not re.fullmatch(_NAME, value):
                    raise GfvlaError(f"{w}: object name {value!r}")
                param[side] = value
                continue
            m = _PLACE.match(value)
            if m is None:
                raise GfvlaError(
                    f"{w}: place part {value!r} is not object[>target]@x,y,z,roll,pitch,yaw[~...]"
                )
            place = {"object": m["obj"], "target": m["target"], "pose": _nums(m["pose"], 6, f"{w} pose")}
            if m["to"]:
                place["relative"] = {
                    "to": m["to"],
                    "offset": _nums(m["offset"], 4, f"{w} offset"),
                    "ref_yaw": _nums(m["ref_yaw"], 1, f"{w} ref_yaw")[0],
                }
            param[side] = place
        if param["left"] is None and param["right"] is None:
            raise GfvlaError(f"{w}: no hand part")
        steps.append({"node": node, "param": param, "reason": "", "verify": ""})
    return {"schema": PLAN_SCHEMA, "steps": steps}
