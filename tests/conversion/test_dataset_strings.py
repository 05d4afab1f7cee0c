"""The gfvla string columns (scene graph, plan, segments, provenance) stay out of LeRobot's `add_frame` (whose
per-episode `embed_images` map pays per column on every row) and are written after `finalize`, in the rewrite
that adds the language columns: the finished dataset holds them with the values `frame_rows` gives, declared
as `build_features` declares them, in its column order."""

from __future__ import annotations

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from fixtures.datasets import CONFIG, analyze, make_episode, spec
from gfvla_conversion.common import schema as S
from gfvla_conversion.write.dataset_meta import EpisodeStrings, write_frame_columns
from gfvla_conversion.write.episode_rows import episode_constants, frame_rows
from gfvla_conversion.write.writer import EnrichedDatasetWriter
from gfvla_dataset import DatasetFiles

pytestmark = pytest.mark.timeout(180)
SEEDS = (0, 3)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A two-episode dataset, with what `LeRobotDataset.create` and `add_frame` were handed along the way."""
    from lerobot.datasets import LeRobotDataset

    created: list[dict] = []
    frame_keys: set[str] = set()
    create, add_frame = LeRobotDataset.create, LeRobotDataset.add_frame

    def spy_create(*args, **kwargs):
        created.append(kwargs["features"])
        return create(*args, **kwargs)

    def spy_add_frame(self, frame, *args, **kwargs):
        frame_keys.update(frame)
        return add_frame(self, frame, *args, **kwargs)

    out = tmp_path_factory.mktemp("strings") / "ds"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(LeRobotDataset, "create", staticmethod(spy_create))
        mp.setattr(LeRobotDataset, "add_frame", spy_add_frame)
        with EnrichedDatasetWriter(out, spec(), engine_config=CONFIG) as w:
            for seed in SEEDS:
                ep = make_episode(seed)
                w.add_episode(ep, analyze(ep.tracks))
    return out, created, frame_keys


def expected_rows(seed: int) -> list[dict]:
    ep = make_episode(seed)
    a = analyze(ep.tracks)
    return list(frame_rows(ep, a, spec(), episode_constants(ep, a, spec(), CONFIG)))


def test_strings_are_not_handed_to_lerobot(written):
    _, created, frame_keys = written
    assert len(created) == 1
    assert not set(S.GF_STRING_COLUMNS) & set(created[0])
    assert not set(S.GF_STRING_COLUMNS) & frame_keys and S.STATE in frame_keys


def test_strings_hold_the_values_frame_rows_gives(written):
    out, _, _ = written
    table = pa.concat_tables(
        t for _, t in DatasetFiles(out).tables(["episode_index", "frame_index", *S.GF_STRING_COLUMNS])
    )
    got = table.to_pylist()
    for episode_index, seed in enumerate(SEEDS):
        want = expected_rows(seed)
        rows = [r for r in got if r["episode_index"] == episode_index]
        assert [r["frame_index"] for r in rows] == list(range(len(want)))
        for r, w in zip(rows, want):
            assert {k: r[k] for k in S.GF_STRING_COLUMNS} == {k: w[k] for k in S.GF_STRING_COLUMNS}
    assert len({r[S.GF_PROVENANCE] for r in got}) == len(SEEDS)  # each episode its own constants


def test_declarations_order_and_stats(written):
    from lerobot.datasets import LeRobotDataset

    out, _, _ = written
    info = json.loads((out / "meta" / "info.json").read_text())
    declared = S.build_features(spec())
    for key in S.GF_STRING_COLUMNS:
        assert info["features"][key] == {**declared[key], "shape": list(declared[key]["shape"])}
    # The order build_features gives, as if LeRobot had written every column; the data files follow info.json.
    assert [k for k in info["features"] if k in declared] == list(declared)
    for path in DatasetFiles(out).data_files():
        schema = pq.read_schema(path)
        assert schema.names == [k for k, f in info["features"].items() if f["dtype"] != "video"]
        hf = json.loads(schema.metadata[b"huggingface"])["info"]["features"]
        assert all(hf[k] == {"dtype": "string", "_type": "Value"} for k in S.GF_STRING_COLUMNS)
        assert pq.ParquetFile(path).metadata.num_row_groups == len(SEEDS)  # one per episode
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert S.GF_ENTROPY in stats and not set(S.GF_STRING_COLUMNS) & set(stats)
    ds = LeRobotDataset("local/ds", root=out, video_backend="pyav")
    assert isinstance(ds[1][S.GF_SCENE_GRAPH], str) and ds[1][S.GF_PLAN] == ds[0][S.GF_PLAN]


def test_an_episode_without_its_strings_is_refused(written, tmp_path):
    import shutil

    out, _, _ = written
    root = tmp_path / "copy"
    shutil.copytree(out, root)
    strings = {0: EpisodeStrings(constant={S.GF_PLAN: "{}"})}  # episode 1 has none
    before = {p: p.read_bytes() for p in DatasetFiles(root).data_files()}
    with pytest.raises(ValueError, match="episode 1 has no value for gf.plan"):
        write_frame_columns(root, {}, strings, S.build_features(spec()))
    assert {p: p.read_bytes() for p in before} == before  # the file it failed on is left as it was
