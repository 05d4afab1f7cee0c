"""`gfvla validate` on a roster with ONE hand: LeRobot stores shape-(1,) features (gf.primitive_index,
gf.subtask_index, and gf.mi / gf.ho_distance with one object) as scalars, not lists; the checks must read both."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from fixtures.datasets import CONFIG, analyze, make_episode, spec, validated
from gfvla_conversion.common.schema import GF_PRIMITIVE_INDEX, DatasetSpec, Roster, RosterEntity

pytestmark = pytest.mark.timeout(120)

ONE_HAND = Roster(
    hands=(RosterEntity("left_hand", "hand", "hand"),),
    objects=(RosterEntity("red_cube", "object", "cube"), RosterEntity("blue_cube", "object", "cube")),
)


@pytest.fixture(scope="module")
def one_hand(tmp_path_factory):
    from dataclasses import replace

    from gfvla_conversion.write.writer import EnrichedDatasetWriter

    out = tmp_path_factory.mktemp("one_hand") / "ds"
    s: DatasetSpec = replace(spec(), roster=ONE_HAND)
    with EnrichedDatasetWriter(out, s, engine_config=CONFIG) as w:
        for seed in (0, 1):
            ep = make_episode(seed)
            w.add_episode(ep, analyze(ep.tracks))
    return out


def test_single_hand_dataset_validates(one_hand):

    [f] = [
        f
        for f in pq.ParquetFile(next((one_hand / "data").rglob("*.parquet"))).schema_arrow
        if f.name == GF_PRIMITIVE_INDEX
    ]
    assert not pa.types.is_list(f.type) and not pa.types.is_fixed_size_list(f.type)  # the case being tested
    assert validated(one_hand) == []
    assert validated(one_hand, check_videos=False, level="quick") == []  # what gfvla convert runs


def test_single_hand_index_out_of_range_is_caught(one_hand, tmp_path):
    import shutil

    from gfvla_conversion.check.validate import has_errors

    bad = tmp_path / "bad"
    shutil.copytree(one_hand, bad)
    f = next((bad / "data").rglob("*.parquet"))
    t = pq.read_table(f)
    i = t.schema.get_field_index(GF_PRIMITIVE_INDEX)
    t = t.set_column(i, t.schema.field(i), pa.array([99] * t.num_rows, t.schema.field(i).type))
    pq.write_table(t, f)
    for level in ("full", "quick"):
        findings = validated(bad, check_videos=False, level=level)
        assert has_errors(findings), level
        assert any("gf.primitive_index" in x.message for x in findings), level
