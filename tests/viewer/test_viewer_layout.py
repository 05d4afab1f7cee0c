"""The layout `gfvla view` writes, read back from the .rrd's blueprint store: its containers and views, the
panel states, that every view has data, legends, the segmentation lanes against the dataset, fixed colours
shared with `gfvla plot`, the depth colour range and the graph layout."""

from __future__ import annotations

import uuid

import numpy as np
import pyarrow.parquet as pq
import pytest
from rerun.experimental import RrdReader

from fixtures.datasets import CONFIG, T, analyze, make_episode, spec
from gfvla_cli.main import main

pytestmark = pytest.mark.timeout(180)

KINDS = {1: "Tabs", 2: "Horizontal", 3: "Vertical", 4: "Grid"}
PAUSED, COLLAPSED = 1, 2


@pytest.fixture(scope="module")
def enriched(tmp_path_factory):
    from gfvla_conversion.write.writer import EnrichedDatasetWriter

    out = tmp_path_factory.mktemp("ds") / "carry"
    with EnrichedDatasetWriter(out, spec(depth=True), engine_config=CONFIG) as w:
        ep = make_episode(0, depth=True)
        w.add_episode(ep, analyze(ep.tracks))
    return out


@pytest.fixture(scope="module")
def rrd(enriched, tmp_path_factory):
    out = tmp_path_factory.mktemp("rrd") / "ep0.rrd"
    assert main(["view", str(enriched), "--episode", "0", "--save", str(out), "--no-progress"]) == 0
    return out


def blueprint_rows(path) -> dict[str, dict]:
    """{blueprint entity path: {component: value}} of the file's one blueprint, later rows winning."""
    reader = RrdReader(path)
    stores = reader.blueprints()
    assert len(stores) == 1
    rows: dict[str, dict] = {}
    for ch in reader.stream(store=stores[0]):
        d = ch.to_record_batch().to_pydict()
        for k, v in d.items():
            if ":" in k and v and v[-1] is not None:
                rows.setdefault(ch.entity_path.lstrip("/"), {})[k] = v[-1]
    return rows


def tree(rows: dict, key: str) -> dict:
    """A container or view as {kind, name, ...children}; views carry their class and origin."""
    r = rows[key]
    if key.startswith("view/"):
        return {
            "kind": r["ViewBlueprint:class_identifier"][0],
            "name": r.get("ViewBlueprint:display_name", [""])[0],
            "origin": r["ViewBlueprint:space_origin"][0],
            "key": key,
        }
    node = {
        "kind": KINDS[r["ContainerBlueprint:container_kind"][0]],
        "name": r.get("ContainerBlueprint:display_name", [""])[0],
        "children": [tree(rows, c) for c in r["ContainerBlueprint:contents"]],
    }
    if "ContainerBlueprint:active_tab" in r:
        node["active"] = r["ContainerBlueprint:active_tab"][0]
    return node


def root(rows: dict) -> dict:
    raw = rows["viewport"]["ViewportBlueprint:root_container"][0]
    return tree(rows, f"container/{uuid.UUID(bytes=bytes(raw))}")


def shape(node: dict):
    """Kinds only: ("Horizontal", [...]) for containers, "TimeSeries:curves/ho_mi" for views."""
    if "children" in node:
        return (node["kind"], [shape(c) for c in node["children"]])
    return f"{node['kind']}:{node['origin']}"


def views(node: dict) -> list[dict]:
    return [node] if "children" not in node else [v for c in node["children"] for v in views(c)]


def data_paths(path) -> set[str]:
    reader = RrdReader(path)
    return {ch.entity_path.lstrip("/") for ch in reader.stream(store=reader.recordings()[0])}


def test_enriched_layout_columns_and_views(rrd):
    rows = blueprint_rows(rrd)
    top = root(rows)
    assert [c["name"] for c in top["children"]] == ["cameras", "curves", "side"]
    assert shape(top) == (
        "Horizontal",
        [
            ("Vertical", [("Tabs", ["2D:cameras/top", "2D:cameras/top_depth"])]),
            (
                "Vertical",
                [
                    "TimeSeries:curves/ho_mi",
                    "TimeSeries:curves/ho_distance",
                    ("Tabs", ["TimeSeries:curves/oo_distance_entropy", "TimeSeries:curves/entropy"]),
                    "TimeSeries:curves/oo_distance",
                    "StateTimeline:segmentation",
                ],
            ),
            (
                "Vertical",
                [
                    ("Tabs", ["Graph:graph", "3D:world"]),
                    (
                        "Tabs",
                        [
                            "TextDocument:plan",
                            "TextLog:language",
                            "TimeSeries:action",
                            "TimeSeries:observation/environment_state",
                            "TimeSeries:observation/state",
                        ],
                    ),
                ],
            ),
        ],
    )
    side_text = top["children"][2]["children"][1]
    assert side_text["active"] == side_text["children"][0]["key"]  # the plan is the tab that opens
    # Every view the blueprint promises has data in the recording.
    have = data_paths(rrd)
    for v in views(top):
        assert any(p == v["origin"] or p.startswith(v["origin"] + "/") for p in have), v


def test_panels_collapsed_and_time_paused_on_frame_index(rrd):
    rows = blueprint_rows(rrd)
    assert rows["blueprint_panel"]["PanelBlueprint:state"] == [COLLAPSED]
    assert rows["selection_panel"]["PanelBlueprint:state"] == [COLLAPSED]
    tp = rows["time_panel"]
    assert tp["TimePanelBlueprint:state"] == [COLLAPSED] and tp["TimePanelBlueprint:play_state"] == [PAUSED]
    assert tp["TimePanelBlueprint:timeline"] == ["frame_index"]


def test_legends_only_where_every_series_fits(rrd):
    from gfvla_viewer.columns import LEGEND_MAX_SERIES

    rows = blueprint_rows(rrd)
    reader = RrdReader(rrd)
    counts = {}
    for ch in reader.stream(store=reader.recordings()[0]):
        d = ch.to_record_batch().to_pydict()
        if "SeriesLines:names" in d:
            counts[ch.entity_path.lstrip("/")] = len(d["SeriesLines:names"][0])
    checked = 0
    for v in views(root(rows)):
        if v["kind"] == "TimeSeries":
            legend = rows[f"{v['key']}/PlotLegend"]["PlotLegend:visible"][0]
            assert legend == (counts[v["origin"]] <= LEGEND_MAX_SERIES), v["origin"]
            checked += 1
    assert checked >= 5
    assert counts["action"] > LEGEND_MAX_SERIES  # 14 named dimensions: names on hover, no legend


def test_plain_dataset_layout(tmp_path):
    from lerobot.datasets import LeRobotDataset

    root_dir = tmp_path / "plain"
    features = {
        "observation.images.front": {
            "dtype": "video",
            "shape": (32, 48, 3),
            "names": ["height", "width", "channels"],
        },
        "observation.state": {"dtype": "float32", "shape": (2,), "names": ["a", "b"]},
        "action": {"dtype": "float32", "shape": (2,), "names": ["a", "b"]},
    }
    ds = LeRobotDataset.create(
        "local/plain", fps=10, features=features, root=root_dir, use_videos=True, video_backend="pyav"
    )
    rng = np.random.default_rng(0)
    for t in range(6):
        ds.add_frame(
            {
                "observation.images.front": rng.integers(0, 255, (32, 48, 3), dtype=np.uint8),
                "observation.state": np.full(2, t, np.float32),
                "action": np.full(2, t, np.float32),
                "task": "wave",
            }
        )
    ds.save_episode(parallel_encoding=False)
    ds.finalize()
    out = tmp_path / "plain.rrd"
    assert main(["view", str(root_dir), "--save", str(out), "--no-progress"]) == 0
    # The same three columns; what a plain dataset lacks is absent, its state and action are the curves.
    assert shape(root(blueprint_rows(out))) == (
        "Horizontal",
        [
            ("Vertical", ["2D:cameras/front"]),
            ("Vertical", ["TimeSeries:action", "TimeSeries:observation/state"]),
            ("Vertical", ["TextDocument:task"]),
        ],
    )


def latest_states(rrd, path: str) -> list[str]:
    """The state a lane shows at every frame (latest-at of its change rows)."""
    reader = RrdReader(rrd)
    changes = {}
    for ch in reader.stream(store=reader.recordings()[0]):
        if ch.entity_path.lstrip("/") == path:
            d = ch.to_record_batch().to_pydict()
            if "StateChange:state" in d:
                changes.update({f: s[0] for f, s in zip(d["frame_index"], d["StateChange:state"])})
    out, state = [], None
    for f in range(T):
        state = changes.get(f, state)
        out.append(state)
    return out


def test_segmentation_lanes_follow_the_relation_column(enriched, rrd):
    from gfvla_data.interactions import NONE
    from gfvla_data.palette import RELATION_LABELS

    table = pq.read_table(
        next((enriched / "data").rglob("*.parquet")), columns=["frame_index", "gf.relation"]
    )
    rel = np.array(table.sort_by("frame_index")["gf.relation"].to_pylist())
    ho, oo = latest_states(rrd, "segmentation/left_hand_HO"), latest_states(rrd, "segmentation/left_hand_OO")
    want_ho = [RELATION_LABELS.get(int(c), "none") if c != NONE else "none" for c in rel[:, 0]]
    want_oo = [RELATION_LABELS.get(int(c), "none") if c != NONE else "none" for c in rel[:, 2]]
    assert ho == want_ho and oo == want_oo
    assert "Coupled-Motion" in ho and "E-OO" in oo  # the fixture's carry really shows both families
    assert not any(p.startswith("segmentation/right_hand") for p in data_paths(rrd))  # absent hand: no lanes


def test_viewer_and_plot_share_the_colours(enriched, rrd):
    from gfvla_data.palette import rgb
    from gfvla_viewer.curves import curves_from_episode
    from gfvla_viewer.reader import open_dataset, read_episode

    reader = RrdReader(rrd)
    lines = {}
    for ch in reader.stream(store=reader.recordings()[0]):
        d = ch.to_record_batch().to_pydict()
        if "SeriesLines:names" in d and "SeriesLines:colors" in d:
            lines[ch.entity_path.lstrip("/")] = dict(
                zip(d["SeriesLines:names"][0], d["SeriesLines:colors"][0])
            )
    fig = curves_from_episode(read_episode(open_dataset(enriched), 0))
    assert fig.ho and len(fig.ho_colors) == len(fig.ho)
    for (label, _, _), color in zip(fig.ho, fig.ho_colors):
        r, g, b = rgb(color)
        assert lines["curves/ho_mi"][label] == (r << 24) | (g << 16) | (b << 8) | 0xFF, label
    left = [c for n, c in lines["curves/ho_mi"].items() if n.startswith("left_hand")]
    assert len(set(left)) == len(left)  # one shade per object


def test_depth_range_is_the_streams_span(rrd):
    reader = RrdReader(rrd)
    for ch in reader.stream(store=reader.recordings()[0]):
        d = ch.to_record_batch().to_pydict()
        if ch.entity_path == "/cameras/top_depth" and ch.is_static and "EncodedDepthImage:depth_range" in d:
            lo, hi = d["EncodedDepthImage:depth_range"][0][0]
            assert 300 <= lo < 400 and 1400 < hi <= 1500  # the fixture's depth: uniform in 300..1500 mm
            assert d["EncodedDepthImage:colormap"][0] is not None
            return
    pytest.fail("no static depth range for cameras/top_depth")


def test_graph_layout_keeps_nodes_apart_and_in_view():
    from gfvla_viewer.columns import GRAPH_BOUNDS, NODE_RADIUS, graph_layout

    (x0, x1), (y0, y1) = GRAPH_BOUNDS
    for hands, objects in ((["left_hand"], ["a"]), (["l", "r"], ["a", "b", "c", "d", "e", "f"])):
        pos = graph_layout(hands, objects)
        pts = np.array(list(pos.values()))
        assert (pts[:, 0] - NODE_RADIUS >= x0).all() and (pts[:, 0] + NODE_RADIUS <= x1).all()
        assert (pts[:, 1] - NODE_RADIUS >= y0).all() and (pts[:, 1] + NODE_RADIUS <= y1).all()
        gaps = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(pts)) * 1e9
        assert gaps.min() > 4 * NODE_RADIUS
        assert all(pos[h][1] < min(pos[o][1] for o in objects) for h in hands)  # hands above the objects
