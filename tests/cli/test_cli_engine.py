"""The `gfvla` CLI's engine commands (graph, tracks, example), in-process through `main(argv)`, plus one run
of the installed console script."""

import argparse
import json
import struct
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest

from gfvla_cli.main import build_parser, main
from gfvla_data.plan import PLAN_SCHEMA, Plan
from gfvla_data.scene_graph import SCHEMA_PATH
from gfvla_data.tracks import read_tracks

GFVLA = Path(sys.executable).with_name("gfvla")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def fails(argv, capsys, *needles) -> str:
    """The command exits 2 with one line `gfvla <cmd>: error: ...` on stderr containing every needle."""
    capsys.readouterr()
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"gfvla {argv[0]}: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert str(n) in lines[0], f"{n!r} not in {lines[0]!r}"
    return lines[0]


@pytest.fixture(scope="module")
def synth(tmp_path_factory) -> Path:
    """A noisy pick-and-place tracks file written by `gfvla tracks synth`."""
    d = tmp_path_factory.mktemp("synth")
    out = d / "pick_place.parquet"
    assert (
        main(
            [
                "tracks",
                "synth",
                "pick_place",
                "--out",
                str(out),
                "--truth",
                str(d / "truth.jsonl"),
                "--noise",
                "0.002",
                "--drop",
                "0.01",
                "--seed",
                "1",
            ]
        )
        == 0
    )
    return out


@pytest.fixture(scope="module")
def graph_run(synth, tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("graph")
    paths = {
        k: d / n
        for k, n in [
            ("out", "graphs.jsonl"),
            ("segments", "segments.json"),
            ("plan", "plan.json"),
            ("plot", "figure.png"),
        ]
    }
    argv = ["graph", str(synth)] + [x for k, p in paths.items() for x in (f"--{k}", str(p))]
    assert main(argv + ["--instruction", "place the red cube next to the blue cuboid"]) == 0
    return paths


# ------------------------------------------------------------------------------------------------------------
# Help


def _subcommand_paths(parser: argparse.ArgumentParser, prefix=()) -> list[tuple[str, ...]]:
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.append((*prefix, name))
                out += _subcommand_paths(sub, (*prefix, name))
    return out


def test_help_of_every_subcommand(capsys):
    paths = _subcommand_paths(build_parser())
    for needed in [
        ("graph",),
        ("example",),
        ("tracks",),
        ("tracks", "check"),
        ("tracks", "resample"),
        ("tracks", "synth"),
    ]:
        assert needed in paths
    for argv in [(), *paths]:
        with pytest.raises(SystemExit) as info:
            main([*argv, "--help"])
        assert info.value.code == 0, argv
        out = capsys.readouterr().out
        assert out.startswith("usage: gfvla" + "".join(f" {a}" for a in argv)), (argv, out[:80])


def test_no_command_prints_help_and_returns_2(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


# ------------------------------------------------------------------------------------------------------------
# gfvla graph


def test_graph_writes_one_valid_graph_per_frame(synth, graph_run):
    tracks = read_tracks(synth)
    lines = graph_run["out"].read_text().splitlines()
    assert len(lines) == tracks.num_frames == 196
    validator = jsonschema.Draft202012Validator(json.loads(SCHEMA_PATH.read_text()))
    frames = []
    edges = set()
    for line in lines:
        d = json.loads(line)
        validator.validate(d)
        frames.append(d["frame_index"])
        assert [n["id"] for n in d["nodes"]] == tracks.names
        edges |= {(e["source"], e["target"], e["relation"]) for e in d["edges"]}
    assert frames == tracks.frame_index.tolist()
    assert ("right_hand", "red_cube", "coupled_motion") in edges
    assert ("red_cube", "blue_cuboid", "e_oo") in edges


def test_graph_segments_and_plan(synth, graph_run):
    seg = json.loads(graph_run["segments"].read_text())
    assert (
        seg["schema"] == "gfvla.segments/1" and seg["num_frames"] == 196 and seg["fps"] == pytest.approx(30.0)
    )
    assert len(seg["subtasks"]) == 1 and seg["primitives"]
    plan = json.loads(graph_run["plan"].read_text())
    assert plan["schema"] == PLAN_SCHEMA == "gfvla.plan/1"
    assert plan["task"] == "place the red cube next to the blue cuboid"
    assert [s["node"] for s in plan["steps"]] == ["PickObjDual", "PlaceObjDual"]
    pick, place = plan["steps"]
    assert pick["param"] == {"left": None, "right": "red_cube"}
    assert place["param"]["left"] is None
    assert (
        place["param"]["right"]["object"] == "red_cube" and place["param"]["right"]["target"] == "blue_cuboid"
    )
    assert len(place["param"]["right"]["pose"]) == 6
    assert all(s["reason"] and s["verify"] for s in plan["steps"]) and plan["final_analysis"]
    Plan.from_dict(plan, where=str(graph_run["plan"]))  # the shape an LLM planner must also produce


def test_graph_plot_is_a_png(graph_run):
    data = graph_run["plot"].read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert 400 <= width <= 6000 and 300 <= height <= 6000, (width, height)
    assert 10_000 < len(data) < 5_000_000
    assert data[-8:-4] == b"IEND"


def test_graph_refuses_existing_outputs_without_force(synth, graph_run, capsys, tmp_path):
    for key in ("out", "segments", "plan", "plot"):
        before = graph_run[key].read_bytes()
        out = tmp_path / "g.jsonl" if key != "out" else graph_run["out"]
        argv = (
            ["graph", synth, "--out", out, f"--{key}", graph_run[key]]
            if key != "out"
            else ["graph", synth, "--out", out]
        )
        fails(argv, capsys, graph_run[key], "exists", "--force")
        assert graph_run[key].read_bytes() == before
        assert not (tmp_path / "g.jsonl").exists()  # nothing was written before refusing


def test_graph_force_overwrites(synth, tmp_path, capsys):
    out = tmp_path / "graphs.jsonl"
    out.write_text("old\n")
    assert main(["graph", str(synth), "--out", str(out), "--force"]) == 0
    assert len(out.read_text().splitlines()) == 196
    assert "196 frames at 30 fps" in capsys.readouterr().err


def test_graph_bad_tracks_file(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text(
        "frame_index,timestamp,entity,kind,label,x,y,z,roll,pitch,yaw\n"
        "0,0.0,left_hand,hand,hand,0.1,0.2,0.1,0,0,0\n"
        "1,0.033,left_hand,hand,hand,nan,0.2,0.1,0,0,0\n"
    )
    fails(
        ["graph", bad, "--out", tmp_path / "g.jsonl"], capsys, bad, "'left_hand'", "frame 1", "x is NaN/inf"
    )
    assert not (tmp_path / "g.jsonl").exists()
    fails(
        ["graph", tmp_path / "absent.parquet", "--out", tmp_path / "g.jsonl"],
        capsys,
        "absent.parquet",
        "no such file",
    )


def test_graph_config_errors(synth, tmp_path, capsys):
    cfg = tmp_path / "engine.yaml"
    cfg.write_text("window_s: 0.5\nwindow_lenght: 2\n")
    fails(
        ["graph", synth, "--out", tmp_path / "g.jsonl", "--config", cfg],
        capsys,
        cfg,
        "'window_lenght'",
        "known options",
    )
    cfg.write_text("mi_threshold: -1\n")
    fails(
        ["graph", synth, "--out", tmp_path / "g.jsonl", "--config", cfg],
        capsys,
        "mi_threshold",
        "out of range",
    )
    assert not (tmp_path / "g.jsonl").exists()


def test_graph_with_config_and_resample(synth, tmp_path, capsys):
    cfg = tmp_path / "engine.json"
    cfg.write_text(json.dumps({"window_mode": "causal", "planar": True}))
    out = tmp_path / "g.jsonl"
    assert main(["graph", str(synth), "--out", str(out), "--config", str(cfg), "--resample-fps", "15"]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 98  # 6.5 s at 15 fps
    assert json.loads(lines[-1])["timestamp"] == pytest.approx(97 / 15, abs=1e-6)


def test_graph_output_path_errors(synth, tmp_path, capsys):
    fails(["graph", synth, "--out", tmp_path / "nowhere" / "g.jsonl"], capsys, "does not exist")
    same = tmp_path / "same.json"
    fails(["graph", synth, "--out", same, "--plan", same], capsys, "must be different files")


# ------------------------------------------------------------------------------------------------------------
# gfvla tracks


def test_tracks_check_prints_json(synth, capsys):
    capsys.readouterr()
    assert main(["tracks", "check", str(synth)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (
        summary["file"] == str(synth) and summary["frames"] == 196 and summary["fps"] == pytest.approx(30.0)
    )
    assert summary["duration_s"] == pytest.approx(195 / 30)
    ents = {e["entity"]: e for e in summary["entities"]}
    assert set(ents) == {"left_hand", "right_hand", "red_cube", "blue_cuboid", "green_prism"}
    assert ents["red_cube"]["kind"] == "object" and ents["red_cube"]["label"] == "cube"
    assert ents["left_hand"]["kind"] == "hand"
    fractions = [e["valid_fraction"] for e in ents.values()]
    assert all(0.95 <= f <= 1.0 for f in fractions) and min(fractions) < 1.0  # --drop 0.01 masked a few


def test_tracks_errors(synth, tmp_path, capsys):
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"not parquet")
    fails(["tracks", "check", bad], capsys, bad, "cannot be read as parquet")
    fails(
        ["tracks", "synth", "juggling", "--out", tmp_path / "t.parquet"], capsys, "'juggling'", "pick_place"
    )
    fails(["tracks", "synth", "pick_place", "--out", synth], capsys, synth, "exists")
    fails(["tracks", "resample", synth, "--fps", "15", "--out", synth], capsys, "exists")


def test_tracks_resample(synth, tmp_path, capsys):
    out = tmp_path / "r.csv"
    assert main(["tracks", "resample", str(synth), "--fps", "10", "--out", str(out)]) == 0
    t = read_tracks(out)
    assert t.fps == pytest.approx(10.0) and t.num_frames == 66 and t.names == read_tracks(synth).names


# ------------------------------------------------------------------------------------------------------------
# gfvla example


def test_example_engine_accuracy(tmp_path, capsys):
    out = tmp_path / "example"
    assert main(["example", "--seeds", "1", "--no-sim", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "sim" not in summary
    engine = summary["engine"]
    assert engine["seeds"] == 1 and engine["noise_m"] > 0 and engine["drop_rate"] > 0
    from gfvla_reproduce.synthetic import SCENARIOS

    assert [r["scenario"] for r in engine["scenarios"]] == list(SCENARIOS)
    mean = engine["mean"]
    assert mean["gra"] >= 0.97, mean
    assert mean["gra_exact"] >= 0.97, mean  # frame-exact, with boundary refinement
    assert mean["tsa"] >= 0.95, mean
    assert engine["boundary_shifts"]["ho:none->coupled_motion"]["count"] >= len(SCENARIOS)
    for row in engine["scenarios"]:
        d = out / "engine" / row["scenario"]
        assert (d / "figure.png").read_bytes()[:8] == PNG_SIGNATURE
        assert json.loads((d / "plan.json").read_text())["schema"] == PLAN_SCHEMA
    printed = capsys.readouterr().out
    assert "mean" in printed and "ho:coupled_motion->docked" in printed
    # The online engine beside the offline one, on the same demos, and the crowded scenarios.
    assert "online against offline" in printed and "crowded tables" in printed
    settings = {s["name"]: s for s in engine["online"]["example_set"]}
    assert settings["offline"]["mean"]["gra_exact"] == pytest.approx(mean["gra_exact"])
    online = settings["online"]
    assert online["mean"]["gra_exact"] >= 0.88 and online["mean"]["plan_right"] == 1.0, online["mean"]
    assert online["mean"]["gra_exact"] > settings["causal windows"]["mean"]["gra_exact"] + 0.2
    assert online["transitions"]["ho:docked->none"]["median"] == 0
    assert [s["name"] for s in engine["online"]["crowded"]] == list(settings)


def test_example_sim_stage_records_converts_validates_and_scores(tmp_path, capsys):
    """The README's main job end to end on one simulated demo and one trial (the default records two of each)."""
    out = tmp_path / "example"
    assert main(["example", "--seeds", "1", "--sim-episodes", "1", "--out", str(out)]) == 0
    sim = json.loads((out / "summary.json").read_text())["sim"]
    assert sim["episodes"] == 1 and len(sim["demos"]) == 1
    demo = sim["demos"][0]
    assert demo["detection_rate"] > 0.95 and demo["median_position_error_m"] < 0.005
    assert sim["mean"]["gra"] >= 0.9 and sim["mean"]["tsa"] == 1.0, sim["mean"]
    for name in ("demos_dataset", "trials_dataset", "demos_no_markers_dataset"):
        assert (out / "sim" / name / "meta" / "info.json").exists()
    # The first demo once more without block markers: the same truth, read by rgbd_blocks+aruco, beside ArUco.
    free = sim["marker_free"]
    assert free["truth_max_difference_m"] < 1e-6
    plain, marked = free["rgbd_blocks"], free["aruco"]
    assert marked["detection_rate"] == demo["detection_rate"]
    assert plain["detection_rate"] >= 0.95 and plain["median_position_error_m"] <= 0.01, plain
    assert abs(plain["gra_exact"] - marked["gra_exact"]) <= 0.03 and plain["tsa"] == 1.0, free
    printed = capsys.readouterr().out
    assert "converted demos against the recordings' ground truth" in printed
    assert "rgbd_blocks+aruco (no markers)" in printed


def test_example_refuses_a_foreign_folder_and_bad_seeds(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("keep me")
    fails(["example", "--seeds", "1", "--out", mine], capsys, mine, "not written by 'gfvla example'")
    assert (mine / "thesis.tex").read_text() == "keep me"
    fails(["example", "--seeds", "0", "--out", tmp_path / "x"], capsys, "--seeds 0")


# ------------------------------------------------------------------------------------------------------------
# The installed console script


def test_console_script(synth):
    assert GFVLA.exists(), GFVLA
    ok = subprocess.run(
        [str(GFVLA), "tracks", "check", str(synth)], capture_output=True, text=True, timeout=120
    )
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["frames"] == 196
