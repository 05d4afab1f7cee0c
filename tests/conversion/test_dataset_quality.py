"""`gfvla score`: a converted dataset scored against the ground truth its sources carry."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from fixtures.datasets import Frames
from gfvla_cli.main import main
from gfvla_conversion.check.quality import score_dataset
from gfvla_conversion.common.episode import SourceEpisode
from gfvla_conversion.common.schema import CameraSpec, DatasetSpec, Roster, RosterEntity
from gfvla_conversion.write.writer import EnrichedDatasetWriter
from gfvla_data.errors import GfvlaError
from gfvla_data.graphs import build_graphs
from gfvla_data.pipeline import analyze
from gfvla_data.scene_graph import write_graphs_jsonl
from gfvla_data.tracks import write_tracks
from gfvla_reproduce.synthetic import make_demo

H, W = 48, 64


def _source(folder, demo, truth_demo):
    """A demo folder whose ground_truth/ holds `truth_demo`'s truth (the same demo, or another for a negative)."""
    gt = folder / "ground_truth"
    gt.mkdir(parents=True)
    write_tracks(truth_demo.truth_tracks, gt / "tracks.parquet")
    write_graphs_jsonl(build_graphs(truth_demo.truth_tracks, truth_demo.truth_labels), gt / "graphs.jsonl")
    (gt / "segments.json").write_text(
        json.dumps({"schema": "gfvla.segments/1", "fps": 30, "subtasks": truth_demo.truth_subtasks})
    )
    steps = [
        {
            "node": n,
            "param": {side: obj, ("right" if side == "left" else "left"): None},
            "reason": "",
            "verify": "",
        }
        for n, side, obj in truth_demo.truth_plan
    ]
    (gt / "plan.json").write_text(json.dumps({"schema": "gfvla.plan/1", "steps": steps}))
    t = demo.tracks
    state = np.zeros((t.num_frames, 14), np.float32)
    return SourceEpisode(
        source=folder,
        source_sha256=hashlib.sha256(str(folder).encode()).hexdigest(),
        kind="demo",
        fps=t.fps,
        timestamps=np.arange(t.num_frames) / t.fps,
        instruction=demo.instruction,
        tracks=t,
        state=state,
        action=state.copy(),
        cameras={"top": Frames(t.num_frames, 0)},
        perception="tracks",
    )


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("quality")
    good = make_demo("stacking", seed=0, noise_m=0.002, drop_rate=0.01)
    other = make_demo("two_hands", seed=0)
    roster = Roster(
        hands=(RosterEntity("left_hand", "hand", "hand"), RosterEntity("right_hand", "hand", "hand")),
        objects=tuple(
            RosterEntity(n, "object", "cube") for n in ("blue_cube", "red_cube", "blue_cuboid", "red_cube_2")
        ),
    )
    spec = DatasetSpec(roster=roster, fps=30, cameras=(CameraSpec("top", H, W),), vcodec="h264")
    out = tmp / "ds"
    with EnrichedDatasetWriter(out, spec) as w:
        ep = _source(tmp / "demo_000000", good, good)
        w.add_episode(ep, analyze(ep.tracks, instruction=ep.instruction))
        wrong = _source(tmp / "demo_000001", good, other)  # the truth of another demo: must score badly
        w.add_episode(wrong, analyze(wrong.tracks, instruction=wrong.instruction))
    return out, good


def test_scores_the_stored_graphs_segments_and_plan(scored):
    out, demo = scored
    right, wrong = score_dataset(out)
    assert right.frames == demo.tracks.num_frames
    assert 0.97 <= right.detection_rate <= 1.0  # 1 % of entity-frames were dropped
    assert right.median_position_error_m < 0.004  # 2 mm noise per axis
    assert right.gra >= 0.97 and right.tsa == 1.0 and right.pc == 1.0 and right.oa == 1.0
    assert right.gra_exact < right.gra
    assert wrong.gra < 0.5 and wrong.tsa == 0.0 and wrong.pc < 1.0


def test_score_command_prints_a_table_and_writes_json(scored, tmp_path, capsys):
    out, _ = scored
    assert main(["score", str(out), "--json", str(tmp_path / "q.json")]) == 0
    table = capsys.readouterr().out
    assert "GRA" in table and "demo_000000" in table and "mean" in table
    rows = json.loads((tmp_path / "q.json").read_text())
    assert [r["episode_index"] for r in rows] == [0, 1]


def test_score_refuses_sources_without_ground_truth(scored, tmp_path):
    out, _ = scored
    import shutil

    shutil.rmtree(out.parent / "demo_000001" / "ground_truth")
    with pytest.raises(GfvlaError, match="no ground_truth"):
        score_dataset(out)
    assert main(["score", str(tmp_path / "nothing")]) == 2
