"""Source makers for the convert tests (small trial bags, small demo folders) and the source-expansion rules."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fixtures.bagmaker import write_rosbag2, write_trial
from fixtures.sources import make_bags, make_demos
from gfvla_conversion.run.roster_file import read_roster_file
from gfvla_conversion.run.sources import expand_sources, source_key
from gfvla_data.errors import GfvlaError


def test_sources_expand_files_folders_and_parents(tmp_path):
    bags = make_bags(tmp_path / "bags", n=2, duration=0.5)
    rb = write_rosbag2(bags / "rb", duration=0.5)
    (bags / "notes.txt").write_text("not a bag")
    got = expand_sources("trials", [bags])
    assert got == [rb, bags / "t0.mcap", bags / "t1.mcap"]  # sorted by name; other files ignored
    assert expand_sources("trials", [bags / "t1.mcap", rb]) == [bags / "t1.mcap", rb]
    with pytest.raises(GfvlaError, match="given twice"):
        expand_sources("trials", [bags, bags / "t0.mcap"])
    with pytest.raises(GfvlaError, match="neither"):
        expand_sources("trials", [tmp_path / "bags" / "notes.txt"])
    with pytest.raises(GfvlaError, match="no such file"):
        expand_sources("demos", [tmp_path / "missing"])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(GfvlaError, match="meta.json"):
        expand_sources("demos", [empty])


def test_source_key_changes_with_the_source(tmp_path):
    p = write_trial(tmp_path / "a.mcap", duration=0.5)
    k = source_key(p)
    assert k == source_key(p) and len(k) == 64
    p.write_bytes(p.read_bytes() + b"\0")
    assert source_key(p) != k


def test_roster_file(tmp_path):
    f = tmp_path / "r.yaml"
    f.write_text(
        "entities:\n  hands: [{name: l}, {id: r, label: gripper}]\n  objects: [cube, {name: b, label: "
        "block}]\n"
    )
    r = read_roster_file(f)
    assert (
        r.names == ["l", "r", "cube", "b"] and r.hands[1].label == "gripper" and r.objects[1].label == "block"
    )
    f.write_text("entities: [1, 2]\n")
    with pytest.raises(GfvlaError, match="hands"):
        read_roster_file(f)
    f.write_text("entities: {hands: [\n")
    with pytest.raises(GfvlaError, match="YAML"):
        read_roster_file(f)


def test_demo_maker_is_small(tmp_path):
    d = make_demos(tmp_path, n=1, frames=4) / "demo_000000"
    meta = json.loads((d / "meta.json").read_text())
    assert meta["num_frames"] == 4 and (d / "tracks.parquet").exists()
    from gfvla_conversion.readers.demos import read_demo

    ep = read_demo(d, "tracks")
    assert next(iter(ep.cameras["top"])).shape == (48, 64, 3) and np.isfinite(ep.state).all()
