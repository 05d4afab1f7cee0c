"""Pure: the plan as short human text for the viewer, the current subtask first.

A gfvla.plan/1 step says `PickObjDual({"left": None, "right": "red_cuboid"})` and
`PlaceObjDual({"right": {"object": ..., "target": ..., "pose": [x y z roll pitch yaw], "relative": ...}})`;
the viewer writes that as "right hand: pick red_cuboid" and "right hand: place red_cuboid at (-0.05, 0.12) m,
yaw 90°". Steps it does not recognise are shown as `plan_text` writes them. The reasons, verifications and the
planner's final analysis stay in the dataset's plan row (the viewer's language rows).
"""

from __future__ import annotations

import math
from typing import Any

from gfvla_data.plan_text import plan_text


def _place_text(obj: dict) -> str:
    name = obj.get("object", "?")
    target = obj.get("target")
    rel = obj.get("relative") or {}
    if target:
        off = rel.get("offset") or []
        gap = f" ({math.hypot(off[0], off[1]) * 100:.1f} cm apart)" if len(off) >= 2 else ""
        return f"place **{name}** next to {target}{gap}"
    pose = obj.get("pose") or []
    if len(pose) >= 6:
        yaw = int(round(math.degrees(pose[5])))  # an int: no "-0°" for a yaw of -0.2°
        return f"place **{name}** at ({pose[0]:.2f}, {pose[1]:.2f}) m, yaw {yaw}°"
    return f"place **{name}** at a free spot"


def step_text(step: Any) -> str:
    """One step as a short sentence: what, with which hand, where."""
    if not isinstance(step, dict) or not isinstance(step.get("param"), dict):
        return plan_text({"steps": [step]}).split(". ", 1)[-1]
    node, param = step.get("node", ""), step["param"]
    parts = []
    for side in ("left", "right"):
        value = param.get(side)
        if value is None:
            continue
        if node.startswith("Pick") and isinstance(value, str):
            parts.append(f"{side} hand: pick **{value}**")
        elif node.startswith("Place") and isinstance(value, dict):
            parts.append(f"{side} hand: {_place_text(value)}")
        else:
            return plan_text({"steps": [step]}).split(". ", 1)[-1]
    return "; ".join(parts) if parts else str(node)


def step_objects(step: Any) -> list[str]:
    if not isinstance(step, dict) or not isinstance(step.get("param"), dict):
        return []
    out = []
    for value in step["param"].values():
        if isinstance(value, str):
            out.append(value)
        elif isinstance(value, dict) and value.get("object"):
            out.append(value["object"])
    return out


def steps_of_subtasks(plan: dict, subtasks: list[dict]) -> dict[int, list[int]]:
    """subtask index -> its plan steps: the k-th subtask moving an object owns the k-th pick and the k-th
    place of that object (the plan's steps name objects, not subtasks)."""
    by_object: dict[str, list[int]] = {}
    for i, s in enumerate(subtasks):
        by_object.setdefault(s.get("object") or "", []).append(i)
    seen: dict[tuple[str, str], int] = {}
    out: dict[int, list[int]] = {i: [] for i in range(len(subtasks))}
    for j, step in enumerate(plan.get("steps", [])):
        kind = str(step.get("node", "")) if isinstance(step, dict) else ""
        for obj in step_objects(step):
            k = seen.get((kind, obj), 0)
            seen[(kind, obj)] = k + 1
            owners = by_object.get(obj, [])
            if k < len(owners):
                out[owners[k]].append(j)
    return out


def _span(s: dict, fps: float) -> str:
    return f"{s['start_frame'] / fps:.2f}–{s['end_frame'] / fps:.2f} s"


def plan_markdown(plan: dict, segments: dict, current: set[int], frame: int) -> str:
    """The text shown from `frame` on while the subtasks `current` run: now (or next), the plan, the subtasks."""
    fps = segments.get("fps") or 1.0
    subtasks = segments.get("subtasks", [])
    owned = steps_of_subtasks(plan, subtasks)
    steps = plan.get("steps", [])
    lines = []
    if current:
        for i in sorted(current):
            s = subtasks[i]
            lines += [
                f"#### ▶ Now ({_span(s, fps)})",
                "",
                f"**{s.get('description') or s.get('label')}**",
                "",
            ]
            lines += [f"- {step_text(steps[j])}" for j in owned.get(i, [])]
            lines.append("")
    else:
        upcoming = [i for i, s in enumerate(subtasks) if s["start_frame"] > frame]
        if upcoming:
            s = subtasks[upcoming[0]]
            lines += [
                f"#### Next (from {s['start_frame'] / fps:.2f} s)",
                "",
                f"{s.get('description') or s.get('label')}",
                "",
            ]
        elif subtasks:
            lines += [f"#### Done: {len(subtasks)} subtask(s) finished", ""]
        else:
            lines += ["#### No subtask found in this episode", ""]
    now_steps = {j for i in current for j in owned.get(i, [])}
    lines += [f"#### Plan: {plan.get('task') or 'task'}", ""]
    for j, step in enumerate(steps):
        text = step_text(step)
        lines.append(f"{j + 1}. ▶ {text}" if j in now_steps else f"{j + 1}. {text}")
    if subtasks:
        lines += ["", "#### Subtasks", ""]
        for i, s in enumerate(subtasks):
            text = f"{_span(s, fps)}: {s.get('description') or s.get('label')}"
            lines.append(f"- ▶ **{text}**" if i in current else f"- {text}")
    return "\n".join(lines)
