"""A marker-free demonstration end to end: the block world records `+no_markers` (plain coloured blocks, the
same seed's motions and physics as with markers), `gfvla convert demos --backend rgbd_blocks+aruco` converts
it, `gfvla score` measures it against the exact truth, and the converted plan executes in the block world."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

TASK, SEED = "spatial_next_to", 0


@pytest.fixture(scope="module")
def marker_free(tmp_path_factory):
    from gfvla_cli.main import main
    from lerobot_env_gfvla.record_demos import record_demos

    root = tmp_path_factory.mktemp("marker_free")
    record_demos(f"{TASK}+no_markers", 1, root / "demos", seed=SEED, progress=False)
    rc = main(
        [
            "convert",
            "demos",
            str(root / "demos"),
            "--out",
            str(root / "ds"),
            "--repo-id",
            "t/marker_free",
            "--backend",
            "rgbd_blocks+aruco",
            "--on-error",
            "fail",
            "--no-progress",
        ]
    )
    assert rc == 0
    return root


def test_no_markers_renders_blocks_without_plates_and_moves_them_alike():
    from lerobot_env_gfvla.sim import BlockWorld
    from lerobot_env_gfvla.tasks import make_layout

    marked = BlockWorld(make_layout(TASK, SEED), "hands")
    plain = BlockWorld(make_layout(f"{TASK}+no_markers", SEED), "hands")
    assert {m.entity for m in marked.markers} > {"left_hand", "right_hand"}
    assert {m.entity for m in plain.markers} == {"left_hand", "right_hand"}
    marked.step(200)
    plain.step(200)
    for b in marked.block_ids:
        assert np.allclose(marked.block_pose(b).pos, plain.block_pose(b).pos, atol=1e-9)


@pytest.mark.slow
def test_a_marker_free_demo_is_read_from_colour_and_depth(marker_free):
    from gfvla_conversion.check.quality import score_dataset

    demo = marker_free / "demos" / "demo_000000"
    objects = yaml.safe_load((demo / "objects.yaml").read_text())["objects"]
    assert {o["entity"] for o in objects} == {"blue_cuboid", "red_cube", "green_prism"}
    [row] = score_dataset(marker_free / "ds")
    # The goals: detection >= 95 %, position error <= 1 cm (median over every entity-frame).
    assert row.detection_rate >= 0.95
    assert row.median_position_error_m <= 0.01
    assert np.degrees(row.median_yaw_error_rad) <= 5.0
    assert row.tsa == 1.0


@pytest.mark.slow
def test_the_converted_marker_free_plan_executes_in_the_block_world(marker_free):
    from gfvla_data.plan import Plan
    from lerobot_env_gfvla.execution import execute_plan

    [data] = sorted((marker_free / "ds" / "data").rglob("*.parquet"))
    plan = Plan.from_dict(json.loads(pq.read_table(data, columns=["gf.plan"])["gf.plan"][0].as_py()))
    run = execute_plan(plan, f"{TASK}+no_markers", SEED)
    assert run.success, run.failed


@pytest.mark.slow
def test_an_object_list_it_cannot_use_stops_the_conversion_in_one_line(marker_free, tmp_path, capsys):
    import shutil

    from gfvla_cli.main import main

    demo = tmp_path / "demo_000000"
    shutil.copytree(marker_free / "demos" / "demo_000000", demo)
    doc = yaml.safe_load((demo / "objects.yaml").read_text())
    doc["objects"][1]["color"] = doc["objects"][0]["color"]  # two objects of one colour
    (demo / "objects.yaml").write_text(yaml.safe_dump(doc))
    argv = ["convert", "demos", str(demo), "--out", str(tmp_path / "ds"), "--repo-id", "t/x"]
    rc = main([*argv, "--backend", "rgbd_blocks+aruco", "--on-error", "fail", "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0
    assert any("objects.yaml" in line and "have one colour" in line for line in err), err
    assert not (tmp_path / "ds").exists()
