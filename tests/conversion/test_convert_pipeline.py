"""gfvla convert: read -> analyze -> shard per source -> aggregate; --on-error skip (report) and fail (nothing
written); existing outputs refused; the gfvla columns and language rows survive aggregation; demos from a
parent folder; the slurm executors' sbatch scripts (submission faked) and their pickled payload run rank by rank."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from fixtures.cli import cli
from fixtures.sources import TOPIC_MAP, bags_one_broken, episode_set, make_demos  # noqa: F401 (the fixture `bags`)
from gfvla_conversion.common import schema as S
from gfvla_data.errors import GfvlaError

pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module")
def converted(bags, tmp_path_factory):
    out = tmp_path_factory.mktemp("conv") / "trials"
    _, rc = cli(
        "convert",
        "trials",
        bags,
        "--out",
        out,
        "--map",
        TOPIC_MAP,
        "--repo-id",
        "local/trials",
        "--no-progress",
    )
    assert rc == 0
    return out


def test_skip_keeps_going_and_reports(converted, bags, capsys):
    report = json.loads(converted.with_name("trials.report.json").read_text())
    assert report["sources"] == 3 and report["episodes"] == 2
    [skip] = report["skipped"]
    assert skip["source"].endswith("t1.mcap") and "truncated" in skip["error"] and "\n" not in skip["error"]
    assert not converted.with_name("trials.partial").exists()


def test_printed_tables(bags, tmp_path, capsys):
    cli(
        "convert",
        "trials",
        bags / "t1.mcap",
        bags / "t0.mcap",
        "--out",
        tmp_path / "o",
        "--map",
        TOPIC_MAP,
        "--no-progress",
    )
    out = capsys.readouterr().out
    assert "1 source(s) skipped" in out and "t1.mcap" in out and "truncated" in out
    for word in ("episodes", "frames", "skipped", "throughput", "time"):
        assert word in out


def test_output_loads_in_lerobot_with_gf_parts(converted):
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/trials", root=converted, video_backend="pyav")
    assert ds.meta.total_episodes == 2
    item = ds[len(ds) - 1]
    for key in (
        S.STATE,
        S.ACTION,
        S.GRAPH_ENCODING,
        S.ENV_STATE,
        S.GF_ENTROPY,
        S.GF_RELATION,
        "observation.images.top",
        "observation.images.oblique",
    ):
        assert key in item, key
    prov = json.loads(item[S.GF_PROVENANCE])
    assert prov["source"].endswith("t2.mcap") and prov["kind"] == "trial"
    # episode columns and language rows survive aggregate_datasets
    eps = ds.meta.episodes
    assert [eps[i]["gf.source"].rsplit("/", 1)[1] for i in range(2)] == ["t0.mcap", "t2.mcap"]
    assert eps[1]["gf.source_sha256"] == prov["source_sha256"]
    assert json.loads(eps[0]["gf.plan"])["schema"] == S.PLAN_SCHEMA
    assert item["language_persistent"][0]["style"] == "plan"
    for f in (converted / "data").rglob("*.parquet"):
        assert "language_persistent" in pq.read_schema(f).names
    from gfvla_conversion.check.validate import has_errors, validate_dataset

    assert not has_errors(validate_dataset(converted))


def test_fail_stops_with_nothing_written(bags, tmp_path):
    out = tmp_path / "f"
    with pytest.raises(GfvlaError, match=r"t1\.mcap: .*truncated"):
        cli(
            "convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--on-error", "fail", "--no-progress"
        )
    assert not out.exists() and not out.with_name("f.partial").exists()


def test_existing_output_and_leftovers_refused(converted, bags, tmp_path):
    with pytest.raises(GfvlaError, match="already exists"):
        cli("convert", "trials", bags, "--out", converted, "--map", TOPIC_MAP)
    left = tmp_path / "x.partial"
    left.mkdir()
    with pytest.raises(GfvlaError, match="--resume"):
        cli("convert", "trials", bags, "--out", tmp_path / "x", "--map", TOPIC_MAP)


def test_resume_refuses_other_sources(bags, tmp_path):
    from gfvla_conversion.run.convert import ConvertOptions, prepare

    out = tmp_path / "r"
    prepare(ConvertOptions("trials", [bags / "t0.mcap"], out, topic_map=TOPIC_MAP, progress=False))
    with pytest.raises(GfvlaError, match="other sources"):
        prepare(
            ConvertOptions(
                "trials", [bags / "t2.mcap"], out, topic_map=TOPIC_MAP, resume=True, progress=False
            )
        )


def test_user_errors_are_one_line(bags, tmp_path):
    with pytest.raises(GfvlaError, match="--map"):
        from gfvla_conversion.run.convert import ConvertOptions

        ConvertOptions("trials", [bags], tmp_path / "o")
    with pytest.raises(GfvlaError, match="none of the 1 source") as err:
        cli(
            "convert",
            "trials",
            bags / "t1.mcap",
            "--out",
            tmp_path / "o",
            "--map",
            TOPIC_MAP,
            "--no-progress",
        )
    src = str(bags / "t1.mcap")
    assert f"(first: {src}: " in str(err.value) and f"{src}: {src}:" not in str(err.value)  # not "X: X: ..."
    with pytest.raises(GfvlaError, match="unknown perception back-end"):
        cli("convert", "demos", bags, "--out", tmp_path / "o", "--backend", "nope")


def test_demos_from_a_parent_folder(tmp_path):
    demos = make_demos(tmp_path / "demos", n=2, frames=12)
    out = tmp_path / "d"
    cli("convert", "demos", demos, "--out", out, "--backend", "tracks", "--no-progress")
    assert [n for _, n in episode_set(out)] == [12, 12]
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset("local/d", root=out, video_backend="pyav")
    assert json.loads(ds[13][S.GF_PROVENANCE])["perception"] == "tracks"
    assert [e.name for e in S.Roster.from_dict(json.loads(ds[0][S.GF_PROVENANCE])["roster"]).entities] == [
        "left_hand",
        "right_hand",
        "red_cube",
    ]


def test_slurm_scripts_and_payload(bags, tmp_path, monkeypatch):
    """The slurm path builds datatrove SlurmPipelineExecutors; sbatch is faked. Running the pickled executors
    rank by rank (as the array tasks would) produces the dataset."""
    import datatrove.executor.slurm as slurm
    import dill

    submitted = []

    def fake_launch(contents, retriever, *args):
        submitted.append((contents, args))
        return str(100 + len(submitted))

    monkeypatch.setattr(slurm, "launch_slurm_job", fake_launch)
    out = tmp_path / "s"
    cli(
        "convert",
        "trials",
        bags / "t0.mcap",
        bags / "t2.mcap",
        "--out",
        out,
        "--map",
        TOPIC_MAP,
        "--executor",
        "slurm",
        "--partition",
        "cpu",
        "--time",
        "01:00:00",
        "--cpus-per-task",
        "3",
        "--mem-per-cpu-gb",
        "5",
        "--workers",
        "8",
        "--stamp-tolerance",
        "0.02",
        "--no-progress",
    )
    jobs = {}  # job name -> first submission (each executor also submits a merge-stats job of the same name)
    for i, (c, a) in enumerate(submitted):
        jobs.setdefault(c.split("#SBATCH --job-name=")[1].split("\n")[0], (c, a, str(101 + i)))
    shard_script, _, shard_id = jobs["gfvla_convert"]
    agg_script, agg_args, _ = jobs["gfvla_convert_aggregate"]
    for line in (
        "#SBATCH --partition=cpu",
        "#SBATCH --cpus-per-task=3",
        "#SBATCH --mem-per-cpu=5G",
        "#SBATCH --time=01:00:00",
        "#SBATCH --array=0-1%8",
        "#SBATCH --job-name=gfvla_convert",
        "#SBATCH --kill-on-invalid-dep=yes",  # a failed shard cancels the jobs after it instead of leaving them
        f"export PATH={Path(sys.executable).parent}:$PATH",  # the jobs run this interpreter's environment
    ):
        assert line in shard_script, line
    assert "#SBATCH --kill-on-invalid-dep=yes" in agg_script
    assert "#SBATCH --array=0-0" in agg_script and "launch_pickled_pipeline" in agg_script
    assert f"--dependency=afterok:{shard_id}" in agg_args
    assert not out.exists()
    partial = out.with_name("s.partial")
    # every array task reads the reader's options from the run spec
    assert json.loads((partial / "run.json").read_text())["reader"]["stamp_tolerance_s"] == 0.02
    monkeypatch.setenv("SLURM_NODELIST", "node1")  # what a slurm array task sees (no scontrol here)
    monkeypatch.setattr(slurm, "expand_slurm_nodelist", lambda nodelist: [nodelist])
    for sub, ranks in (("shards", [1, 0]), ("aggregate", [0])):
        with open(tmp_path / "s.slurm" / sub / "executor.pik", "rb") as fh:
            ex = dill.load(fh)
        for r in ranks:
            ex._run_for_rank(r)
    assert len(episode_set(out)) == 2 and not partial.exists()
