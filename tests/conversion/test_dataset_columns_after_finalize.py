"""The engine's columns stay out of LeRobot's `add_frame` and are written after `finalize` with their
statistics, and the dataset is the one LeRobot writes when every column goes through `add_frame`: the same
values and Arrow types in the data files, the same `datasets` features, the same meta/episodes statistics
columns (values, types, order) and the same meta/stats.json. Two rosters: two hands (every feature a list) and
one hand (the per-hand indices become scalar columns)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from fixtures.datasets import CONFIG, ROSTER, analyze, make_episode, spec
from gfvla_conversion.common import schema as S
from gfvla_conversion.write.episode_rows import episode_constants, frame_rows
from gfvla_conversion.write.writer import AFTER_FINALIZE, EnrichedDatasetWriter
from gfvla_dataset import DatasetFiles

pytestmark = pytest.mark.timeout(240)
SEEDS = (0, 3)
ONE_HAND = dataclasses.replace(ROSTER, hands=ROSTER.hands[:1])


def _spec(roster):
    return dataclasses.replace(spec(depth=True), roster=roster)


def _gfvla(out, sp):
    with EnrichedDatasetWriter(out, sp, engine_config=CONFIG) as w:
        for seed in SEEDS:
            ep = make_episode(seed, depth=True)
            w.add_episode(ep, analyze(ep.tracks))
    return out


def _lerobot(out, sp):
    """Every numeric column through LeRobot's add_frame (no string columns: those are another test's)."""
    from lerobot.datasets import LeRobotDataset

    from gfvla_conversion.lerobot_changes.streaming_encoder import wait_for_encoders
    from gfvla_conversion.write.encoding import depth_encoder, rgb_encoder

    features = {k: v for k, v in S.build_features(sp).items() if k not in S.GF_STRING_COLUMNS}
    ds = LeRobotDataset.create(
        "local/ref",
        fps=int(sp.fps),
        features=features,
        root=out,
        robot_type=sp.robot_type,
        use_videos=True,
        video_backend="pyav",
        rgb_encoder=rgb_encoder(sp.vcodec),
        depth_encoder=depth_encoder(),
        streaming_encoding=True,
    )
    for seed in SEEDS:
        ep = make_episode(seed, depth=True)
        a = analyze(ep.tracks)
        for row in frame_rows(ep, a, sp, episode_constants(ep, a, sp, CONFIG)):
            for k in S.GF_STRING_COLUMNS:
                row.pop(k)
            wait_for_encoders(ds)
            ds.add_frame(row)
        ds.save_episode(parallel_encoding=False)
    ds.finalize()
    return out


@pytest.fixture(scope="module", params=[ROSTER, ONE_HAND], ids=["two_hands", "one_hand"])
def pair(request, tmp_path_factory):
    root = tmp_path_factory.mktemp("after_finalize")
    sp = _spec(request.param)
    return _gfvla(root / "gfvla", sp), _lerobot(root / "lerobot", sp)


def _table(root, kind):
    files = DatasetFiles(root)
    paths = files.data_files() if kind == "data" else files.episode_files()
    return pa.concat_tables(pq.read_table(p) for p in paths)


def test_engine_columns_are_not_handed_to_lerobot(tmp_path, monkeypatch):
    from lerobot.datasets import LeRobotDataset

    created, frame_keys = [], set()
    create, add_frame = LeRobotDataset.create, LeRobotDataset.add_frame
    monkeypatch.setattr(
        LeRobotDataset,
        "create",
        staticmethod(lambda *a, **k: created.append(k["features"]) or create(*a, **k)),
    )
    monkeypatch.setattr(
        LeRobotDataset,
        "add_frame",
        lambda self, frame, *a, **k: frame_keys.update(frame) or add_frame(self, frame, *a, **k),
    )
    _gfvla(tmp_path / "ds", _spec(ROSTER))
    assert set(created[0]) == set(S.build_features(_spec(ROSTER))) - AFTER_FINALIZE
    assert not AFTER_FINALIZE & frame_keys and S.STATE in frame_keys
    assert set(S.ENGINE_NUMERIC_COLUMNS) <= AFTER_FINALIZE


def test_data_files_hold_what_lerobot_writes(pair):
    ours, ref = (_table(r, "data") for r in pair)
    cols = [c for c in ref.column_names if not c.startswith("language_")]
    assert set(S.ENGINE_NUMERIC_COLUMNS) <= set(cols)
    for c in cols:
        assert ours.schema.field(c).type == ref.schema.field(c).type, c
        assert ours.column(c).equals(ref.column(c)), c
    hf = [json.loads(t.schema.metadata[b"huggingface"])["info"]["features"] for t in (ours, ref)]
    assert {k: hf[0][k] for k in cols} == {k: hf[1][k] for k in cols}


def test_info_declares_what_lerobot_declares(pair):
    ours, ref = (json.loads((r / "meta" / "info.json").read_text())["features"] for r in pair)
    for k in S.ENGINE_NUMERIC_COLUMNS:
        assert ours[k] == ref[k], k
    assert [k for k in ours if k in ref] == list(ref)  # the same order


def test_episode_statistics_are_lerobots(pair):
    ours, ref = (_table(r, "episodes") for r in pair)
    stats = [c for c in ref.column_names if c.startswith("stats/")]
    assert any(c.startswith(f"stats/{S.GF_MI}/") for c in stats)
    assert [c for c in ours.column_names if c.startswith("stats/")] == stats
    for c in stats:
        assert ours.schema.field(c).type == ref.schema.field(c).type, c
        assert ours.column(c).equals(ref.column(c)), c


def test_stats_json_is_lerobots(pair):
    ours, ref = (json.loads((r / "meta" / "stats.json").read_text()) for r in pair)
    assert ours.keys() == ref.keys()
    for k in ref:
        assert ours[k] == ref[k], k


def test_loads_in_lerobot_with_the_engine_columns(pair):
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/ours", root=pair[0], video_backend="pyav")
    item = ds[len(ds) - 1]
    for k in S.ENGINE_NUMERIC_COLUMNS:
        assert k in item, k
    assert np.isfinite(np.asarray(ds.meta.stats[S.GF_MI]["mean"])).all()
