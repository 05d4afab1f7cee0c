"""The Hub dataset card of a converted dataset: every column documented, and every figure the one the dataset
holds (recomputed here from the parquet files by another path than the card's)."""

from __future__ import annotations

import json
from collections import Counter

import pyarrow.parquet as pq
import pytest
import yaml

from fixtures.datasets import CONFIG, FPS, T
from fixtures.hub import DETECTION, MASKED_RED_CUBE_FRAMES, write_demo_dataset
from gfvla_conversion.common import schema as S
from gfvla_conversion.hub.dataset_card import build_card, card_description, read_card_facts
from gfvla_data.scene_graph import SceneGraph

pytestmark = pytest.mark.timeout(240)
REPO = "me/letter_demos"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_demo_dataset(tmp_path_factory.mktemp("card") / "demos")


@pytest.fixture(scope="module")
def card(dataset) -> str:
    return str(build_card(dataset, REPO, tags=["letters"]))


def frames(dataset):
    return pq.read_table(sorted((dataset / "data").rglob("*.parquet"))[0]).to_pylist()


def table_row(text: str, first_cell: str, section: str | None = None) -> list[str]:
    """The cells of the Markdown table row whose first cell is `first_cell` (in the `## section`, if given)."""
    if section is not None:
        text = text.split(f"\n### {section}", 1)[1].split("\n#", 1)[0]
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[0] == first_cell:
            return cells
    raise AssertionError(f"no table row {first_cell!r}")


def test_every_column_is_documented_with_units_and_meaning(dataset, card):
    features = json.loads((dataset / "meta" / "info.json").read_text())["features"]
    gf = [k for k in features if k.startswith("gf.")]
    assert len(gf) == 12
    for key in features:
        row = table_row(card, f"`{key}`")
        dtype, shape, units, meaning, policy = row[1:6]
        assert dtype == features[key]["dtype"] and shape == str(tuple(features[key]["shape"]))
        assert units and meaning and "not written by gfvla" not in meaning, key
        expected = (
            "no"
            if key.startswith(("gf.", "language_"))
            else "yes"
            if key.startswith("observation.") or key == "action"
            else "bookkeeping"
        )
        assert policy == expected, key
    assert table_row(card, f"`{S.GF_MI}`")[3] == "nats" and table_row(card, f"`{S.GF_HO_DISTANCE}`")[3] == "m"
    assert table_row(card, f"`{S.GRAPH_ENCODING}`")[5] == "yes"
    # the vector layouts are this roster's names
    assert (
        "`left_hand.red_cube`, `left_hand.blue_cube`, `right_hand.red_cube`"
        in table_row(card, f"`{S.GF_MI}`")[6]
    )


def test_graph_encoding_layout_is_this_rosters(card):
    # 2 hands + 2 objects: N = 4, length 8*4 + 4*16 = 96
    assert "Length 96 = 8N + 4N² with N = 4" in card
    assert table_row(card, "[16, 24)")[1].startswith("`red_cube`")
    assert table_row(card, "[32, 48)")[1].startswith("`coupled_motion` adjacency, 4×4")
    assert table_row(card, "[80, 96)")[1].startswith("`t_oo`")
    slots = [table_row(card, str(i), "Entity roster")[1] for i in range(4)]
    assert slots == ["`left_hand`", "`right_hand`", "`red_cube`", "`blue_cube`"]


def test_figures_are_the_datasets(dataset, card):
    rows = frames(dataset)
    assert len(rows) == 2 * T
    assert f"**frames:** {2 * T} at {FPS} fps" in card and "**Episodes:** 2 (2 demo)" in card
    assert "**Recorded success:** 1 of 2" in card
    # engine configuration and thresholds as stored in the provenance
    prov = json.loads(rows[0][S.GF_PROVENANCE])
    assert prov["engine_config"]["window_s"] == CONFIG.window_s == 0.5
    for option, value in prov["engine_config"].items():
        shown = table_row(card, f"`{option}`")[1]
        assert shown == (
            str(value).lower()
            if isinstance(value, bool)
            else f"{value:g}"
            if isinstance(value, float)
            else str(value)
        ), option
    assert table_row(card, "`mi_threshold`")[2] == "nats" and table_row(card, "`ho_distance_m`")[2] == "m"
    # detection: reported by perception (episode 0 only) and the valid poses of the stored graphs
    for name, rate in DETECTION.items():
        assert table_row(card, f"`{name}`")[1] == f"{rate:.1%} (1 ep.)"
    valid = Counter()
    per_ep = Counter(r["episode_index"] for r in rows)
    for r in rows:
        for node in SceneGraph.from_json(r[S.GF_SCENE_GRAPH]).nodes:
            valid[(r["episode_index"], node.id)] += node.valid
    red = (valid[(0, "red_cube")] / per_ep[0] + valid[(1, "red_cube")] / per_ep[1]) / 2
    assert valid[(0, "red_cube")] == T - MASKED_RED_CUBE_FRAMES
    assert table_row(card, "`red_cube`")[2] == f"{red:.1%}"
    assert table_row(card, "`right_hand`")[1:4] == ["not reported", "n/a", "0"]  # absent from both episodes
    # share of frames per relation, from gf.relation
    ho = Counter(r[S.GF_RELATION][0] for r in rows)
    shown = table_row(card, "`left_hand` (HO)")
    assert shown[1:] == [f"{ho.get(c, 0) / len(rows):.1%}" for c in range(5)]
    assert ho[1] > 0  # the carry is Coupled-Motion somewhere
    # per-episode provenance and the tasks
    ep0, ep1 = table_row(card, "0", "Episodes"), table_row(card, "1", "Episodes")
    seg0 = json.loads(rows[0][S.GF_SEGMENTS])
    assert ep0[1:4] == [str(T), "demo", "demo_0.mp4"] and ep0[4] == prov["source_sha256"][:12]
    assert ep0[5] == "aruco" and ep0[6] == "87.5%" and ep0[7] == "yes"
    assert ep0[8:10] == [str(len(seg0["subtasks"])), str(len(seg0["primitives"]))]
    assert ep1[7] == "no" and ep1[10] == "stack the red cube on the blue cube"
    assert (
        "| put the red cube by the blue cube | 1 |" in card
        and "| stack the red cube on the blue cube | 1 |" in card
    )


def test_card_is_lerobots_with_gfvla_tags_usage_and_citation(card):
    meta = yaml.safe_load(card.split("---\n")[1])
    assert meta["tags"][:2] == ["LeRobot", "gfvla"] and "letters" in meta["tags"]
    assert meta["task_categories"] == ["robotics"] and meta["license"] == "apache-2.0"
    assert meta["configs"][0]["data_files"] == "data/*/*.parquet"
    assert "This dataset was created using [LeRobot]" in card  # LeRobot's template, info.json included
    assert '"codebase_version": "v3.0"' in card
    assert f'LeRobotDataset("{REPO}")' in card and f"gfvla view {REPO} --episode 0" in card
    assert f"lerobot-train --dataset.repo_id={REPO}" in card
    assert "eprint        = {2508.05342}" in card and "Shunlei Li" in card
    assert "[arXiv:2508.05342](https://arxiv.org/abs/2508.05342)" in card


def test_dry_run_prints_the_card_that_push_sends(dataset, card, capsys):
    from gfvla_cli.main import main

    assert main(["push", str(dataset), "--repo-id", REPO, "--tags", "letters", "--dry-run"]) == 0
    out = capsys.readouterr()
    assert out.out.strip() == card.strip()
    assert "not pushed (--dry-run)" in out.err


def test_a_dataset_without_gfvla_columns_says_so(dataset, tmp_path):
    import shutil

    plain = tmp_path / "plain"
    shutil.copytree(dataset, plain)
    info = json.loads((plain / "meta" / "info.json").read_text())
    info["features"] = {
        k: v for k, v in info["features"].items() if not k.startswith("gf.") and k != S.GRAPH_ENCODING
    }
    (plain / "meta" / "info.json").write_text(json.dumps(info))
    text = card_description(read_card_facts(plain), REPO)
    assert "It has no gfvla columns" in text and "| `observation.state` |" in text
