"""Viewer pieces without a dataset on disk: the depth dequantizer against LeRobot's, row-by-row logging equal
to the columns (what the benchmark compares), the blueprint of a plain dataset."""

from __future__ import annotations

import numpy as np
import rerun as rr
from rerun.experimental import RrdReader

from gfvla_viewer.blueprint import build_blueprint
from gfvla_viewer.columns import Series, scalar_series
from gfvla_viewer.video import DEPTH_DEFAULTS, _dequantize


def test_depth_dequantizer_matches_lerobot():
    from lerobot.datasets.depth_utils import dequantize_depth

    codes = np.arange(0, 4096, dtype=np.uint16).reshape(64, 64)
    for args in (DEPTH_DEFAULTS, {**DEPTH_DEFAULTS, "use_log": False, "depth_max": 3.0}):
        want = dequantize_depth(
            codes, **args, output_unit="mm", output_tensor=False, output_channel_last=True
        )
        np.testing.assert_array_equal(_dequantize(codes, args), np.asarray(want).reshape(codes.shape))


def _chunk_values(series: Series, columnar: bool, tmp) -> dict:
    rec = rr.RecordingStream("gfvla_test")
    mem = rec.memory_recording()
    rows = series.rows
    if columnar:
        rec.send_columns(
            series.path, indexes=[rr.TimeColumn("frame_index", sequence=rows)], columns=series.columns()
        )
    else:
        for i, r in enumerate(rows):
            rec.set_time("frame_index", sequence=int(r))
            rec.log(series.path, series.row(i))
    rec.flush()
    path = tmp / ("cols.rrd" if columnar else "rows.rrd")
    path.write_bytes(mem.drain_as_bytes())
    out: dict = {}
    for ch in RrdReader(path).stream():
        d = ch.to_record_batch().to_pydict()
        if "frame_index" not in d:
            continue  # recording properties
        for k, v in d.items():
            if ":" in k:
                out.setdefault(k, []).extend(zip(d["frame_index"], v))
    return {k: sorted(v, key=lambda x: x[0]) for k, v in out.items()}


def test_rows_log_the_same_data_as_columns(tmp_path):
    scalars = scalar_series("s", np.arange(12.0).reshape(4, 3), ["a", "b", "c"])
    ragged = Series(
        "g", rr.GraphEdges, np.arange(3), {"edges": [("a", "b"), ("a", "b"), ("b", "c")]}, np.array([1, 0, 2])
    )
    for s in (scalars, ragged):
        cols = _chunk_values(s, True, tmp_path)
        assert cols and cols == _chunk_values(s, False, tmp_path)


def test_plain_blueprint_has_cameras_series_and_language_only():
    bp = build_blueprint({"observation/state", "action", "task", "language/subtask"}, ["cameras/front"])
    kinds = set()

    def walk(node):
        kinds.add(type(node).__name__)
        for child in getattr(node, "contents", None) or []:
            walk(child)

    walk(bp.root_container)
    text = " ".join(kinds)
    assert "GraphView" not in text and "Spatial3DView" not in text
    for kind in ("Spatial2DView", "TimeSeriesView", "TextLogView", "TextDocumentView"):
        assert kind in text, kind


PLAN = {
    "task": "build an L",
    "steps": [
        {"node": "PickObjDual", "param": {"left": None, "right": "red_cuboid"}, "reason": "r"},
        {
            "node": "PlaceObjDual",
            "param": {
                "left": None,
                "right": {
                    "object": "red_cuboid",
                    "target": None,
                    "pose": [-0.0498, 0.1152, 0.0242, 0.0, 0.0, 1.5769],
                },
            },
        },
        {"node": "PickObjDual", "param": {"left": "red_cube", "right": None}},
        {
            "node": "PlaceObjDual",
            "param": {
                "left": {
                    "object": "red_cube",
                    "target": "red_cuboid",
                    "pose": [0] * 6,
                    "relative": {"to": "red_cuboid", "offset": [-0.0852, -0.0006, 0, 0]},
                },
                "right": None,
            },
        },
    ],
}
SEGMENTS = {
    "fps": 10.0,
    "subtasks": [
        {
            "start_frame": 10,
            "end_frame": 30,
            "object": "red_cuboid",
            "description": "move red cuboid with the right hand",
        },
        {
            "start_frame": 40,
            "end_frame": 60,
            "object": "red_cube",
            "description": "move red cube to red cuboid",
        },
    ],
}


def test_plan_text_is_short_and_puts_the_current_step_first():
    from gfvla_viewer.plan_view import plan_markdown, step_text

    assert step_text(PLAN["steps"][1]) == "right hand: place **red_cuboid** at (-0.05, 0.12) m, yaw 90°"
    assert step_text(PLAN["steps"][3]) == "left hand: place **red_cube** next to red_cuboid (8.5 cm apart)"
    flat = {
        "node": "PlaceObjDual",
        "param": {"left": {"object": "c", "target": None, "pose": [0.08, 0.1, 0, 0, 0, -0.003]}},
    }
    assert step_text(flat) == "left hand: place **c** at (0.08, 0.10) m, yaw 0°"
    now = plan_markdown(PLAN, SEGMENTS, {1}, 45)
    head = now.split("#### Plan")[0]
    assert head.startswith("#### ▶ Now (4.00–6.00 s)") and "move red cube to red cuboid" in head
    assert "pick **red_cube**" in head and "red_cuboid**" not in head.split("red cube to")[0]
    assert "3. ▶ left hand: pick" in now and "1. right hand" in now  # the current steps marked in the plan
    assert "[" not in now  # no raw JSON poses
    assert plan_markdown(PLAN, SEGMENTS, set(), 0).startswith("#### Next (from 1.00 s)")
    assert plan_markdown(PLAN, SEGMENTS, set(), 35).startswith("#### Next (from 4.00 s)")
    assert plan_markdown(PLAN, SEGMENTS, set(), 70).startswith("#### Done: 2 subtask(s)")


def test_object_looks_from_roster_names_and_labels():
    from gfvla_data.palette import NAMED_COLORS, UNKNOWN_OBJECT_COLOR, rgb
    from gfvla_viewer.shapes import object_look

    prism = object_look("green_prism")
    assert (
        prism.shape == "prism" and prism.mesh[0].shape == (6, 3) and prism.color == rgb(NAMED_COLORS["green"])
    )
    assert object_look("red_cuboid").half_size == (0.05, 0.025, 0.025)
    assert object_look("block_3", "cuboid").shape == "cuboid"  # the label names the shape
    odd = object_look("thing")
    assert odd.shape == "cube" and odd.color == rgb(UNKNOWN_OBJECT_COLOR)


def test_hand_hues_never_mix():
    from gfvla_data.palette import hand_object_color, hand_side

    left = [hand_object_color("left_hand", 0, o) for o in range(6)]
    right = [hand_object_color("right_gripper", 1, o) for o in range(6)]
    assert len(set(left)) == 6 and len(set(right)) == 6 and not set(left) & set(right)
    assert [hand_side(h, i) for i, h in enumerate(["h0", "h1"])] == ["left", "right"]  # unnamed: roster order
