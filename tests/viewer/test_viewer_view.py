"""`gfvla view` / `gfvla plot` on tiny datasets: the written .rrd read back with RrdReader (entity paths, row
counts, graph edges at a frame = the dataset's scene-graph column), a plain LeRobot dataset, one-line errors."""

from __future__ import annotations

import json
import re

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from fixtures.datasets import CONFIG, T, analyze, make_episode, spec
from gfvla_cli.main import main

pytestmark = pytest.mark.timeout(180)  # video encoding once hung in a multi-encoder process (see notes)

PLAIN_T, PLAIN_EPISODES = 12, 2


@pytest.fixture(scope="module")
def enriched(tmp_path_factory):
    from gfvla_conversion.write.writer import EnrichedDatasetWriter

    out = tmp_path_factory.mktemp("ds") / "carry"
    with EnrichedDatasetWriter(out, spec(depth=True), engine_config=CONFIG) as w:
        for seed in range(2):
            ep = make_episode(seed, depth=True)
            w.add_episode(ep, analyze(ep.tracks))
    return out


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """A LeRobot dataset without gfvla columns: an AV1 camera, named state/action, language rows."""
    from lerobot.datasets import LeRobotDataset

    from gfvla_conversion.write.dataset_meta import write_language_columns

    root = tmp_path_factory.mktemp("plain") / "plain"
    names = ["j0", "j1", "gripper"]
    features = {
        "observation.images.front": {
            "dtype": "video",
            "shape": (32, 48, 3),
            "names": ["height", "width", "channels"],
        },
        "observation.state": {"dtype": "float32", "shape": (3,), "names": names},
        "action": {"dtype": "float32", "shape": (3,), "names": names},
    }
    ds = LeRobotDataset.create(
        "local/plain", fps=10, features=features, root=root, use_videos=True, video_backend="pyav"
    )
    rng = np.random.default_rng(0)
    for _ in range(PLAIN_EPISODES):
        for t in range(PLAIN_T):
            ds.add_frame(
                {
                    "observation.images.front": rng.integers(0, 255, (32, 48, 3), dtype=np.uint8),
                    "observation.state": np.full(3, t, np.float32),
                    "action": np.full(3, -t, np.float32),
                    "task": "wave",
                }
            )
        ds.save_episode(parallel_encoding=False)
    ds.finalize()
    row = {
        "role": "assistant",
        "content": "wave the arm",
        "style": "subtask",
        "timestamp": 0.0,
        "camera": None,
        "tool_calls": None,
    }
    write_language_columns(root, {e: [row] for e in range(PLAIN_EPISODES)})
    return root


def chunks_by_path(path, recording=None):
    """{entity path: [(chunk, record batch as dict)]} of one recording of an .rrd."""
    from rerun.experimental import RrdReader

    reader = RrdReader(path)
    store = recording if recording is not None else reader.recordings()[0]
    out: dict[str, list] = {}
    for ch in reader.stream(store=store):
        out.setdefault(ch.entity_path, []).append((ch, ch.to_record_batch().to_pydict()))
    return out


def column(chunks, path, name, static=False):
    """(frame_index list, values list) of a component column at `path`, merged over chunks, sorted by frame."""
    rows = []
    for ch, d in chunks.get(path, []):
        if name in d and ch.is_static == static:
            frames = d.get("frame_index", [None] * len(d[name]))
            rows += list(zip(frames, d[name]))
    rows.sort(key=lambda r: (r[0] is None, r[0]))
    return [r[0] for r in rows], [r[1] for r in rows]


def view(*argv) -> int:
    return main(["view", *map(str, argv), "--no-progress"])


@pytest.fixture(scope="module")
def enriched_rrd(enriched, tmp_path_factory):
    out = tmp_path_factory.mktemp("rrd") / "ep1.rrd"
    assert view(enriched, "--episode", 1, "--save", out) == 0
    return out


def test_enriched_entities_and_rows(enriched_rrd):
    c = chunks_by_path(enriched_rrd)
    want = {
        "/cameras/top",
        "/cameras/top_depth",
        "/observation/state",
        "/action",
        "/curves/entropy",
        "/curves/ho_mi",
        "/curves/ho_distance",
        "/curves/oo_distance",
        "/curves/oo_distance_entropy",
        "/segmentation/left_hand_HO",
        "/segmentation/left_hand_OO",
        "/plan",
        "/graph",
        "/world/hands/left_hand",
        "/world/objects/red_cube",
        "/world/objects/blue_cube",
        "/world/relations",
        "/language/plan",
        "/language/subtask",
        "/language/motion",
    }
    assert want <= set(c), want - set(c)
    for path, name in [
        ("/curves/ho_mi", "Scalars:scalars"),
        ("/observation/state", "Scalars:scalars"),
        ("/graph", "GraphEdges:edges"),
        ("/graph", "GraphNodes:node_ids"),
        ("/cameras/top", "VideoFrameReference:timestamp"),
        ("/cameras/top_depth", "EncodedDepthImage:blob"),
        ("/world/objects/red_cube", "Boxes3D:centers"),
    ]:
        frames, _ = column(c, path, name)
        assert frames == list(range(T)), (path, name)
    # The camera frustum, from the calibration in gf.provenance, sits where the camera is.
    _, translations = column(c, "/world/cameras/top", "Transform3D:translation", static=True)
    assert np.allclose(translations[0], [0, 0, 0.8])
    _, pinholes = column(c, "/world/cameras/top", "Pinhole:image_from_camera", static=True)
    assert len(pinholes) == 1
    # The camera is the episode's own H.264 span (an asset), not decoded frames.
    _, blobs = column(c, "/cameras/top", "AssetVideo:blob", static=True)
    assert len(blobs) == 1
    _, names = column(c, "/observation/state", "SeriesLines:names", static=True)
    assert names[0][0] == "left_x"
    # The absent right hand is roster padding: no curve for it.
    _, mi_names = column(c, "/curves/ho_mi", "SeriesLines:names", static=True)
    assert mi_names[0] == ["left_hand - red_cube", "left_hand - blue_cube"]


def dataset_edges(root, episode: int) -> list[set]:
    from gfvla_data.scene_graph import SceneGraph

    t = pq.read_table(
        next((root / "data").rglob("*.parquet")), columns=["episode_index", "frame_index", "gf.scene_graph"]
    )
    t = t.filter(pc.equal(t["episode_index"], episode)).sort_by("frame_index")
    return [SceneGraph.from_json(s).edge_set() for s in t["gf.scene_graph"].to_pylist()]


def rrd_edges(node_ids: list[str], edges: list[dict]) -> set:
    """Typed edges of one graph row: every edge runs source -> relation node -> target."""
    rel_nodes = {n: re.fullmatch(r"(.+) -\[(\w+)\]-> (.+)", n) for n in node_ids}
    out = set()
    for e in edges:
        m = rel_nodes.get(e["second"])
        if m:
            assert m.group(1) == e["first"]
            assert {"first": e["second"], "second": m.group(3)} in edges
            out.add((m.group(1), m.group(3), m.group(2)))
    return out


def test_graph_edges_follow_the_scene_graph_column(enriched, enriched_rrd):
    c = chunks_by_path(enriched_rrd)
    frames, edges = column(c, "/graph", "GraphEdges:edges")
    _, nodes = column(c, "/graph", "GraphNodes:node_ids")
    truth = dataset_edges(enriched, 1)
    busy = next(f for f in range(T) if len(truth[f]) >= 2)  # hand -> block and block -> block
    for f in (0, busy, T - 1):
        assert rrd_edges(nodes[f], edges[f]) == truth[f], f
    assert truth[0] == set() and edges[0] == []  # edges appear and disappear with the frames
    assert all(rrd_edges(nodes[f], edges[f]) == truth[f] for f in range(T))


def test_several_episodes_one_file_one_recording_each(enriched, tmp_path, monkeypatch):
    from rerun.experimental import RrdReader

    monkeypatch.chdir(tmp_path)
    assert view(enriched, "--episode", 0, 1) == 0  # default: --save ./<dataset>_episodes_0-1.rrd
    out = tmp_path / "carry_episodes_0-1.rrd"
    recs = RrdReader(out).recordings()
    assert sorted(r.recording_id for r in recs) == ["carry_episode_0", "carry_episode_1"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no temporary left behind
    for rec in recs:
        frames, _ = column(chunks_by_path(out, rec), "/curves/ho_mi", "Scalars:scalars")
        assert frames == list(range(T))


def test_plain_dataset_shows_cameras_state_action_language(plain, tmp_path):
    out = tmp_path / "plain.rrd"
    assert view(plain, "--episode", 1, "--save", out) == 0
    c = chunks_by_path(out)
    assert {"/cameras/front", "/observation/state", "/action", "/language/subtask", "/task"} <= set(c)
    assert not any(p.startswith(("/graph", "/curves", "/world")) for p in c)
    frames, _ = column(c, "/cameras/front", "VideoFrameReference:timestamp")  # AV1: an asset, not decoded
    assert frames == list(range(PLAIN_T))
    frames, values = column(c, "/observation/state", "Scalars:scalars")
    assert frames == list(range(PLAIN_T)) and values[5] == [5.0, 5.0, 5.0]
    _, texts = column(c, "/language/subtask", "TextLog:text")
    assert texts == [["wave the arm"]]


def test_user_errors_are_one_line_and_write_nothing(enriched, plain, tmp_path, capsys):
    out = tmp_path / "x.rrd"
    old = tmp_path / "old"
    (old / "meta").mkdir(parents=True)
    (old / "meta" / "info.json").write_text(json.dumps({"codebase_version": "v2.1", "fps": 10}))
    cases = [
        ((tmp_path / "missing", "--save", out), "no such dataset"),
        ((tmp_path, "--save", out), "not a LeRobot dataset"),
        ((old, "--save", out), "convert_dataset_v21_to_v30"),
        ((enriched, "--episode", 0, 7, "--save", out), "has 2 episodes"),
        ((enriched, "--save", tmp_path / "x.mp4"), "ends in .rrd"),
        ((enriched, "--save", tmp_path / "nodir" / "x.rrd"), "does not exist"),
    ]
    for argv, msg in cases:
        assert view(*argv) == 2
        err = capsys.readouterr().err.strip()
        assert msg in err and len(err.splitlines()) == 1, err
    assert not out.exists()
    out.write_bytes(b"keep")
    assert view(enriched, "--save", out) == 2
    assert "exists" in capsys.readouterr().err and out.read_bytes() == b"keep"
    assert view(enriched, "--save", out, "--force") == 0 and out.stat().st_size > 1000
    assert main(["plot", str(plain), "--episode", "0", "--out", str(tmp_path / "p.png")]) == 2
    assert "no gf.* columns" in capsys.readouterr().err


def test_output_modes_are_exclusive(enriched, tmp_path):
    with pytest.raises(SystemExit):
        main(["view", str(enriched), "--save", str(tmp_path / "a.rrd"), "--spawn"])
    with pytest.raises(SystemExit):
        main(["view", str(enriched), "--spawn", "--serve"])


def test_plot_from_dataset_matches_the_analysis(enriched, tmp_path):
    from gfvla_viewer.curves import curves_from_episode
    from gfvla_viewer.plotting import curves_from_analysis
    from gfvla_viewer.reader import open_dataset, read_episode

    out = tmp_path / "fig.png"
    assert main(["plot", str(enriched), "--episode", "1", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", str(enriched), "--episode", "1", "--out", str(out)]) == 2  # exists
    ep = make_episode(1, depth=True)
    want = curves_from_analysis(analyze(ep.tracks))
    got = curves_from_episode(read_episode(open_dataset(enriched), 1))
    assert [h[0] for h in got.ho] == [h[0] for h in want.ho] and [o[0] for o in got.oo] == [
        o[0] for o in want.oo
    ]
    for (_, a_mi, a_d), (_, b_mi, b_d) in zip(got.ho, want.ho):
        np.testing.assert_allclose(a_mi, b_mi, atol=1e-5)
        np.testing.assert_allclose(a_d, b_d, atol=1e-5)
    for (ha, ho_a, oo_a), (hb, ho_b, oo_b) in zip(got.bars, want.bars):
        assert ha == hb and (ho_a == ho_b).all() and (oo_a == oo_b).all()
    assert [s[2] for s in got.subtasks] == [s[2] for s in want.subtasks]
