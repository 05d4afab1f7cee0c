"""The enriched dataset as written: LeRobot loads it with the documented keys, dtypes and shapes; language
rows, episode columns and the scene graphs come back; `gfvla validate` passes and catches inflicted damage."""

from __future__ import annotations

import argparse
import json
import shutil

import numpy as np
import pytest
import torch

from fixtures.datasets import CONFIG, FPS, H, T, W, analyze, make_episode, spec, validated
from gfvla_conversion.common import schema as S
from gfvla_conversion.write.writer import EnrichedDatasetWriter
from gfvla_data.errors import GfvlaError
from gfvla_data.scene_graph import SceneGraph, decode_edges
from gfvla_data.tracks import Entity

pytestmark = pytest.mark.timeout(180)  # video encoding once hung in a multi-encoder process (see notes)


def write(out, n_episodes=2, depth=True, seed0=0):
    with EnrichedDatasetWriter(out, spec(depth=depth), engine_config=CONFIG) as w:
        for s in range(seed0, seed0 + n_episodes):
            ep = make_episode(s, depth=depth)
            w.add_episode(ep, analyze(ep.tracks))
    return out


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write(tmp_path_factory.mktemp("ds") / "carry")


def load(root, **kw):
    from lerobot.datasets import LeRobotDataset

    return LeRobotDataset("local/carry", root=root, video_backend="pyav", **kw)


def cli(*argv) -> int:
    from gfvla_conversion.cli import add_parser

    parser = argparse.ArgumentParser(prog="gfvla")
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args([str(a) for a in argv])
    return args.func(args)


def test_keys_dtypes_shapes(dataset):
    ds = load(dataset)
    assert ds.meta.total_episodes == 2 and len(ds) == 2 * T
    item = ds[T + 15]
    r = S.Roster.from_dict(json.loads(item[S.GF_PROVENANCE])["roster"])
    n = len(r.entities)
    want = {
        "observation.images.top": ((3, H, W), torch.float32),
        "observation.images.top_depth": ((1, H, W), torch.float32),
        S.STATE: ((14,), torch.float32),
        S.ACTION: ((14,), torch.float32),
        S.ENV_STATE: ((6 * 2,), torch.float32),
        S.GRAPH_ENCODING: ((8 * n + 4 * n * n,), torch.float32),
        S.GF_ENTROPY: ((n * 3,), torch.float32),
        S.GF_MI: ((2 * 2,), torch.float32),
        S.GF_HO_DISTANCE: ((4,), torch.float32),
        S.GF_OO_DISTANCE: ((4,), torch.float32),
        S.GF_OO_DISTANCE_ENTROPY: ((4,), torch.float32),
        S.GF_RELATION: ((8,), torch.int64),
        S.GF_PRIMITIVE_INDEX: ((2,), torch.int64),
        S.GF_SUBTASK_INDEX: ((2,), torch.int64),
    }
    for key, (shape, dtype) in want.items():
        assert tuple(item[key].shape) == shape, key
        assert item[key].dtype == dtype, key
    for key in S.GF_STRING_COLUMNS:
        assert isinstance(item[key], str), key
    assert item["episode_index"].item() == 1 and item["frame_index"].item() == 15
    assert item["task"] == "put the red cube by the blue cube"
    assert ds.meta.features[S.STATE]["names"][0] == "left_x"
    assert ds.meta.features[S.ENV_STATE]["names"][:2] == ["red_cube.x", "red_cube.y"]
    assert ds.meta.features["observation.images.top_depth"]["info"]["is_depth_map"] is True
    # No NaN anywhere (undefined information is the -1 sentinel) and stats.json is standard JSON.
    assert all(torch.isfinite(item[k]).all() for k in want)
    stats = (dataset / "meta" / "stats.json").read_text()
    json.loads(stats, parse_constant=lambda c: pytest.fail(f"stats.json holds {c}"))


def test_policy_sees_observation_keys_only(dataset):
    from lerobot.configs.types import FeatureType
    from lerobot.utils.feature_utils import dataset_to_policy_features

    pf = dataset_to_policy_features(load(dataset).meta.features)
    assert not [k for k in pf if k.startswith("gf.")]
    assert pf[S.GRAPH_ENCODING].type == FeatureType.STATE
    assert pf[S.ENV_STATE].type == FeatureType.ENV
    assert pf["observation.images.top"].type == FeatureType.VISUAL


def test_scene_graph_columns_agree(dataset):
    ds = load(dataset)
    enc = S.Roster.from_dict(json.loads(ds[0][S.GF_PROVENANCE])["roster"]).encoding()
    ep = make_episode(0, depth=True)
    a = analyze(ep.tracks)
    carried = 0
    for t in range(T):
        item = ds[t]
        g = SceneGraph.from_json(item[S.GF_SCENE_GRAPH])
        assert g.to_dict() == a.graphs[t].to_dict()
        assert decode_edges(item[S.GRAPH_ENCODING].numpy(), enc) == g.edge_set()
        rel = item[S.GF_RELATION].numpy().reshape(2, 4)
        assert (rel[1] == [0, -1, 0, -1]).all()  # right_hand is not in this episode
        ho = {(s, tg) for s, tg, r in g.edge_set() if r in ("coupled_motion", "docked")}
        assert (rel[0, 0] != 0) == (("left_hand", "red_cube") in ho)
        if rel[0, 0] != 0:
            assert rel[0, 1] == 0  # roster object slot of red_cube
            carried += 1
    assert carried > 5  # the hand carries the cube for a while: the test data exercises the relations
    right = 1
    ent = ds[5][S.GF_ENTROPY].numpy().reshape(4, 3)
    assert (ent[right] == S.UNDEFINED).all() and (ent[[0, 2, 3]] >= 0).all()


def test_language_rows(dataset):
    ds = load(dataset)
    ep = make_episode(1, depth=True)
    seg = analyze(ep.tracks).segmentation
    rows = ds[T + 3]["language_persistent"]
    assert rows == ds[2 * T - 1]["language_persistent"]  # broadcast over the episode
    styles = [r["style"] for r in rows]
    assert styles.count("plan") == 1 and styles.count("subtask") == len(seg.subtasks) >= 1
    assert styles.count("motion") == len(seg.primitives) >= 1
    plan = next(r for r in rows if r["style"] == "plan")
    assert plan["timestamp"] == 0.0 and plan["content"].startswith(
        "1. PickObjDual(left=red_cube, right=None): "
    )
    sub = [r for r in rows if r["style"] == "subtask"]
    assert [r["content"] for r in sub] == [s.description for s in seg.subtasks]
    assert [r["timestamp"] for r in sub] == pytest.approx([s.start_frame / FPS for s in seg.subtasks])
    assert all(r["role"] == "assistant" and r["camera"] == "" and r["tool_calls"] == [] for r in rows)
    assert ds[0]["language_events"] == []


def test_samples_batch_with_default_collate(dataset):
    """lerobot-dataset-viz batches with torch's default_collate, which refuses None anywhere in a sample."""
    ds = load(dataset)
    batch = torch.utils.data.default_collate([ds[T], ds[T + 1]])
    assert batch[S.GF_SCENE_GRAPH][1] == ds[T + 1][S.GF_SCENE_GRAPH]
    assert batch["language_persistent"][0]["style"] == ["plan", "plan"]  # rows sorted by time: the plan first


def test_episode_columns_and_filter(dataset):
    ds = load(dataset)
    ep = ds.meta.episodes[1]
    assert ep["gf.source"] == "/data/demo_1.mp4" and ep["gf.kind"] == "demo" and ep["gf.success"] is True
    assert json.loads(ep["gf.plan"])["schema"] == S.PLAN_SCHEMA and ep["gf.num_subtasks"] >= 1
    assert json.loads(ds[T][S.GF_PLAN]) == json.loads(ep["gf.plan"])
    prov = json.loads(ds[T][S.GF_PROVENANCE])
    assert prov["source_sha256"] == make_episode(1).source_sha256
    assert prov["engine_config"]["mi_threshold"] == CONFIG.mi_threshold and prov["perception"] == "tracks"
    only = load(dataset, episode_filter=lambda e: e["gf.source"].endswith("demo_1.mp4"))
    assert len(only) == T and only[0]["episode_index"].item() == 1


def test_validate_passes(dataset, capsys):

    assert validated(dataset) == []
    assert cli("validate", dataset) == 0


@pytest.fixture
def damaged(dataset, tmp_path):
    out = tmp_path / "damaged"
    shutil.copytree(dataset, out)
    return out


def findings_of(root, capsys):
    rc = cli("validate", root)
    out = capsys.readouterr().out
    return rc, out


def test_validate_catches_cut_parquet(damaged, capsys):
    path = damaged / "data" / "chunk-000" / "file-000.parquet"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    rc, out = findings_of(damaged, capsys)
    assert rc == 1 and "error: data/chunk-000/file-000.parquet: cannot be read" in out


def test_validate_catches_deleted_video(damaged, capsys):
    rel = "videos/observation.images.top/chunk-000/file-000.mp4"
    (damaged / rel).unlink()
    rc, out = findings_of(damaged, capsys)
    assert rc == 1 and f"error: {rel}: missing" in out


def test_validate_catches_wrong_total_frames(damaged, capsys):
    info_path = damaged / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["total_frames"] += 3
    info_path.write_text(json.dumps(info))
    rc, out = findings_of(damaged, capsys)
    assert rc == 1 and "error: meta/info.json: total_frames is 83" in out


def test_validate_catches_bad_graph_and_stale_columns(damaged, capsys):
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = damaged / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(path)
    graphs = table.column(S.GF_SCENE_GRAPH).to_pylist()
    g = json.loads(graphs[7])
    g["edges"] = [{"source": "left_hand", "target": "red_cube", "relation": "grasps", "mi": None}]
    graphs[7] = json.dumps(g)
    table = table.set_column(table.column_names.index(S.GF_SCENE_GRAPH), S.GF_SCENE_GRAPH, pa.array(graphs))
    pq.write_table(table, path)
    ep_path = damaged / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    et = pq.read_table(ep_path)
    et = et.set_column(et.column_names.index("gf.success"), "gf.success", pa.array([False, True]))
    pq.write_table(et, ep_path)
    rc, out = findings_of(damaged, capsys)
    assert rc == 1
    assert "episode 0 frame 7: gf.scene_graph does not match gfvla.scene_graph/1 at edges/0/relation" in out
    assert "meta/episodes: episode 0: columns ['gf.success'] disagree" in out
    assert cli("restore-meta", damaged) == 0
    assert "gf.success" not in findings_of(damaged, capsys)[1]


def test_gfvla_entry_point_runs_validate(dataset, tmp_path, capsys):
    from gfvla_cli.main import main

    assert main(["validate", str(dataset)]) == 0
    assert main(["validate", str(tmp_path / "nope")]) == 2
    assert "no such dataset directory" in capsys.readouterr().err


def test_spec_for_takes_the_episode_cameras():
    from gfvla_conversion.write.episode_rows import spec_for

    s = spec_for(make_episode(0, depth=True), S.Roster.from_tracks(make_episode(0).tracks), vcodec="h264")
    assert s.cameras == (S.CameraSpec("top", H, W, depth=True),) and s.fps == FPS
    assert s.roster.hand_names == ["left_hand"] and s.roster.object_names == ["red_cube", "blue_cube"]


def test_validate_missing_dataset_is_a_user_error(tmp_path):
    with pytest.raises(GfvlaError, match="no such dataset directory"):
        cli("validate", tmp_path / "nope")


def test_existing_output_is_refused(dataset):
    with pytest.raises(GfvlaError, match="already exists"):
        EnrichedDatasetWriter(dataset, spec(depth=True))


def test_bad_episode_is_refused_and_writer_goes_on(tmp_path):
    out = tmp_path / "ds"
    with EnrichedDatasetWriter(out, spec(depth=False), engine_config=CONFIG) as w:
        bad = make_episode(0)
        bad.state = bad.state[:-1]
        with pytest.raises(GfvlaError, match="demo_0.mp4: state do not cover"):
            w.add_episode(bad, analyze(bad.tracks))
        nan = make_episode(0)
        nan.action[4, 2] = np.nan
        with pytest.raises(GfvlaError, match="action is NaN/inf at frame 4"):
            w.add_episode(nan, analyze(nan.tracks))
        stranger = make_episode(1)
        tr = stranger.tracks
        tr.entities = (tr.entities[0], Entity("green_cube", "object", "cube"), tr.entities[2])
        with pytest.raises(GfvlaError, match=r"\['green_cube'\] are not in the dataset roster"):
            w.add_episode(stranger, analyze(tr))
        assert not out.exists() and w.partial.exists()  # built aside until the end
        good = make_episode(2)
        assert w.add_episode(good, analyze(good.tracks)).episode_index == 0
    assert out.exists() and not w.partial.exists()
    assert load(out).meta.total_episodes == 1


def test_error_inside_block_leaves_nothing(tmp_path):
    out = tmp_path / "ds"
    with pytest.raises(RuntimeError):
        with EnrichedDatasetWriter(out, spec(depth=False), engine_config=CONFIG) as w:
            ep = make_episode(0)
            w.add_episode(ep, analyze(ep.tracks))
            raise RuntimeError("reader crashed")
    assert not out.exists() and not (tmp_path / "ds.partial").exists()


def test_features_refuse_bad_names():
    with pytest.raises(GfvlaError, match="contain '/'"):
        S.Roster(
            hands=(S.RosterEntity("a/b", "hand", "hand"),), objects=(S.RosterEntity("c", "object", "c"),)
        )
    with pytest.raises(GfvlaError, match="at least one hand and one object"):
        S.Roster(hands=(), objects=(S.RosterEntity("c", "object", "c"),))
    feats = S.build_features(spec())
    assert not [k for k, ft in feats.items() if k.startswith("observation.") and ft["dtype"] == "string"]
    assert np.all([("/" not in k) for k in feats])
