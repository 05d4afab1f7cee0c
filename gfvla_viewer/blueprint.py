"""The default layout, designed to be read at a glance on one screen (checked at 1600x1000 in the web viewer):

    | cameras           | information curves            | scene graph / 3D world (tabs) |
    | (RGB / depth tab  | HO MI, HO distance, OO ...,   |-------------------------------|
    |  per camera)      | segmentation lanes            | plan / state / action / ...   |

Rerun's side panels start collapsed, the time panel collapsed to its slider and paused at the first frame. Built
from what the episode has: a plain LeRobot dataset gets its cameras, state and action as the curves, and its
task and language rows; demos and trials differ only in what they carry (trials have no depth, for instance).
"""

from __future__ import annotations

from collections.abc import Mapping

import rerun.blueprint as rrb

from gfvla_viewer.columns import GRAPH_BOUNDS

# (entity path, view title) of the information time series, in reading order.
HAND_KEY = "left hand purples, right hand browns"
CURVE_VIEWS = (
    ("curves/ho_mi", f"HO mutual information (nats): {HAND_KEY}"),
    ("curves/ho_distance", f"HO distance (m): {HAND_KEY}"),
    ("curves/oo_distance_entropy", "OO distance entropy (nats)"),
    ("curves/oo_distance", "OO distance (m)"),
    ("curves/entropy", "entropy per entity, summed over axes (nats)"),
)
TABBED_WITH = {"curves/entropy": "curves/oo_distance_entropy"}  # shown as a second tab of that view
DEPTH_SUFFIX = "_depth"
TEXT_PATHS = ("graph", "plan", "task")
COLUMN_SHARES = {"cameras": 3.0, "curves": 4.0, "side": 3.2}


def camera_views(camera_paths: list[str]) -> list[rrb.Spatial2DView | rrb.Tabs]:
    """One pane per camera; its depth stream (`<cam>_depth`) is a second tab of the same pane."""
    paths = list(dict.fromkeys(camera_paths))
    out = []
    for p in paths:
        if p.endswith(DEPTH_SUFFIX) and p[: -len(DEPTH_SUFFIX)] in paths:
            continue
        name = p.split("/", 1)[-1]
        rgb_view = rrb.Spatial2DView(origin=p, name=name)
        depth = p + DEPTH_SUFFIX
        if depth in paths:
            out.append(rrb.Tabs(rgb_view, rrb.Spatial2DView(origin=depth, name=f"{name} depth"), name=name))
        else:
            out.append(rgb_view)
    return out


def _time_series(path: str, name: str, legend: bool) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(
        origin=path, name=name, plot_legend=rrb.PlotLegend(corner="RightTop", visible=legend)
    )


def _vector_paths(series_paths: set[str]) -> list[str]:
    return [
        p
        for p in sorted(series_paths)
        if not p.startswith(("curves/", "segmentation/", "world/", "language/", "cameras/"))
        and p not in TEXT_PATHS
    ]


def curve_views(series_paths: set[str], legends: Mapping[str, bool]) -> list:
    present = {p: name for p, name in CURVE_VIEWS if p in series_paths}
    views = []
    for p, name in present.items():
        if p in TABBED_WITH and TABBED_WITH[p] in present:
            continue
        view = _time_series(p, name, legends.get(p, True))
        partner = next((q for q, host in TABBED_WITH.items() if host == p and q in present), None)
        views.append(
            rrb.Tabs(view, _time_series(partner, present[partner], legends.get(partner, True)), name=name)
            if partner
            else view
        )
    if any(p.startswith("segmentation/") for p in series_paths):
        views.append(
            rrb.StateTimelineView(origin="segmentation", name="segmentation: HO and OO relation per hand")
        )
    return views


def scene_views(series_paths: set[str], eye: rrb.EyeControls3D | None) -> list:
    out = []
    if "graph" in series_paths:
        (x0, x1), (y0, y1) = GRAPH_BOUNDS
        off = rrb.archetypes.ForceLink(enabled=False)
        out.append(
            rrb.GraphView(
                origin="graph",
                name="scene graph",
                visual_bounds=rrb.VisualBounds2D(x_range=[x0, x1], y_range=[y0, y1]),
                force_link=off,
                force_many_body=rrb.archetypes.ForceManyBody(enabled=False),
                force_collision_radius=rrb.archetypes.ForceCollisionRadius(enabled=False),
            )
        )
    if any(p.startswith("world/") for p in series_paths):
        out.append(rrb.Spatial3DView(origin="world", name="3D world", eye_controls=eye))
    return out


def text_views(series_paths: set[str], legends: Mapping[str, bool], vectors_shown: bool) -> list:
    out = []
    if "plan" in series_paths:
        out.append(rrb.TextDocumentView(origin="plan", name="plan"))
    elif "task" in series_paths:
        out.append(rrb.TextDocumentView(origin="task", name="task"))
    if any(p.startswith("language/") for p in series_paths):
        out.append(rrb.TextLogView(origin="language", name="language rows"))
    if not vectors_shown:
        out += [
            _time_series(p, p.replace("/", "."), legends.get(p, True)) for p in _vector_paths(series_paths)
        ]
    return out


def build_blueprint(
    series_paths: set[str],
    camera_paths: list[str],
    legends: Mapping[str, bool] | None = None,
    eye: rrb.EyeControls3D | None = None,
) -> rrb.Blueprint:
    """`legends`: per time-series path whether its legend is shown (default yes); `eye`: the 3D view's camera."""
    legends = legends or {}
    columns, shares = [], []
    cams = camera_views(camera_paths)
    if cams:
        columns.append(
            rrb.Vertical(*cams, name="cameras")
            if len(cams) <= 2
            else rrb.Grid(*cams, grid_columns=2, name="cameras")
        )
        shares.append(COLUMN_SHARES["cameras"] * (1.0 if len(cams) <= 2 else 1.6))
    curves = curve_views(series_paths, legends)
    vectors_as_curves = not curves  # a plain dataset: its state and action are the curves
    if vectors_as_curves:
        curves = [
            _time_series(p, p.replace("/", "."), legends.get(p, True)) for p in _vector_paths(series_paths)
        ]
    if curves:
        segmentation = isinstance(curves[-1], rrb.StateTimelineView)
        shares_c = [1.0] * (len(curves) - segmentation) + [1.25] * segmentation  # four lanes need the room
        columns.append(rrb.Vertical(*curves, row_shares=shares_c, name="curves"))
        shares.append(COLUMN_SHARES["curves"])
    side = []
    scene = scene_views(series_paths, eye)
    if scene:
        side.append(rrb.Tabs(*scene, name="scene") if len(scene) > 1 else scene[0])
    text = text_views(series_paths, legends, vectors_as_curves)
    if text:
        side.append(rrb.Tabs(*text, name="plan and rows", active_tab=0) if len(text) > 1 else text[0])
    if side:
        columns.append(rrb.Vertical(*side, row_shares=[1.0, 1.1][: len(side)], name="side"))
        shares.append(COLUMN_SHARES["side"])
    layout = rrb.Horizontal(*columns, column_shares=shares) if len(columns) > 1 else columns[0]
    return rrb.Blueprint(
        layout,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="frame_index", play_state="paused"),
    )
