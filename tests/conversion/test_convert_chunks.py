"""The chunk layout of a conversion: sources cut into contiguous chunks (at most --chunk-episodes each, a
multiple of the workers), what marks a chunk complete, one chunk becoming the dataset without
aggregate_datasets, several being aggregated in source order, and --encoder-threads reaching LeRobotDataset.create."""

from __future__ import annotations

import json

import pytest

from fixtures.cli import cli
from fixtures.sources import TOPIC_MAP, episode_set, make_bags
from gfvla_conversion.readers.timebase import RunTimeBase
from gfvla_conversion.run.chunk_manifest import discard_chunk, read_manifest
from gfvla_conversion.run.run_spec import PlannedSource, ReaderOptions, RunSpec, chunk_layout

pytestmark = pytest.mark.timeout(240)


@pytest.mark.parametrize(
    "n,k,workers",
    [(1, 100, 1), (8, 100, 1), (8, 100, 2), (8, 3, 1), (250, 100, 2), (7, 2, 3), (3, 100, 8), (10, 1, 1)],
)
def test_chunk_layout(n, k, workers):
    chunks = chunk_layout(list(range(n)), k, workers)
    assert [i for c in chunks for i in c] == list(range(n))  # contiguous, in order, every source once
    assert all(0 < len(c) <= k for c in chunks)
    assert max(map(len, chunks)) - min(map(len, chunks)) <= 1
    assert len(chunks) % workers == 0 or len(chunks) == n
    assert len(chunks) >= min(n, workers)
    if workers == 1 and n <= k:
        assert len(chunks) == 1  # the common case: one chunk, which becomes the dataset


def test_chunk_layout_balances_ranks():
    chunks = chunk_layout(list(range(250)), 100, 2)
    assert len(chunks) == 4  # not 3 (2 chunks for rank 0, 1 for rank 1)


def test_a_chunk_is_complete_only_with_manifest_and_dataset(tmp_path):
    plan = RunSpec(
        kind="trials",
        out=str(tmp_path / "o"),
        repo_id="local/o",
        on_error="skip",
        sources=[PlannedSource(0, "a", "k" * 64)],
        spec={},
        engine_config={},
        reader=ReaderOptions(),
        time_base=RunTimeBase(None),
        chunks=[[0]],
    )
    plan.chunks_dir.mkdir(parents=True)
    assert read_manifest(plan, 0) is None
    plan.manifest_file(0).write_text(
        json.dumps({"chunk": 0, "episodes": 1, "frames": 3, "converted": [], "skipped": []})
    )
    assert read_manifest(plan, 0) is None  # killed between the manifest and the rename
    (plan.chunk_dir(0) / "meta").mkdir(parents=True)
    (plan.chunk_dir(0) / "meta" / "info.json").write_text("{}")
    assert read_manifest(plan, 0).frames == 3
    plan.manifest_file(0).write_text(
        json.dumps({"chunk": 0, "episodes": 0, "frames": 0, "converted": [], "skipped": [{"index": 0}]})
    )
    assert read_manifest(plan, 0) is not None  # every source skipped: no dataset needed
    plan.chunk_dir(0).with_name("c00000.partial").mkdir()
    discard_chunk(plan, 0)
    assert list(plan.chunks_dir.iterdir()) == []


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    return make_bags(tmp_path_factory.mktemp("bags"), n=3, duration=0.5, broken=1)


def test_one_chunk_is_the_dataset_several_are_aggregated(bags, tmp_path, monkeypatch):
    from lerobot.datasets import LeRobotDataset

    from gfvla_conversion.run import finish

    calls, threads = [], []
    real_aggregate, real_create = finish.aggregate, LeRobotDataset.create.__func__

    def spy_aggregate(*a, **kw):
        calls.append(a)
        return real_aggregate(*a, **kw)

    def spy_create(cls, *a, **kw):
        threads.append(kw.get("encoder_threads"))
        return real_create(cls, *a, **kw)

    monkeypatch.setattr(finish, "aggregate", spy_aggregate)  # gfvla's call of LeRobot's aggregate_datasets
    monkeypatch.setattr(LeRobotDataset, "create", classmethod(spy_create))
    one = tmp_path / "one"
    cli(
        "convert", "trials", bags, "--out", one, "--map", TOPIC_MAP, "--encoder-threads", "1", "--no-progress"
    )
    assert calls == [] and threads == [1]  # one chunk dataset, renamed into place
    rep = json.loads(one.with_name("one.report.json").read_text())
    assert rep["chunks"] == 1 and rep["episodes"] == 2 and len(rep["skipped"]) == 1
    several = tmp_path / "several"
    cli(
        "convert",
        "trials",
        bags,
        "--out",
        several,
        "--map",
        TOPIC_MAP,
        "--chunk-episodes",
        "1",
        "--no-progress",
    )
    assert len(calls) == 1 and len(calls[0][1]) == 2  # two chunks with episodes (the broken bag's holds none)
    assert episode_set(several) == episode_set(one)
    eps = [json.loads(p)["source"] for p in _column(several, "gf.provenance")]
    assert [e.rsplit("/", 1)[1] for e in eps] == ["t0.mcap", "t2.mcap"]  # source order
    from fixtures.datasets import validated

    assert validated(several, check_videos=False) == []
    assert validated(one, check_videos=False) == []


def _column(root, name):
    import pyarrow.parquet as pq

    out = []
    for f in sorted((root / "data").rglob("*.parquet")):
        t = pq.read_table(f, columns=["episode_index", name]).to_pylist()
        seen = set()
        for r in t:
            if r["episode_index"] not in seen:
                seen.add(r["episode_index"])
                out.append(r[name])
    return out
