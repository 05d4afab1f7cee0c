"""`gfvla validate` catches what breaks a dataset: a truncated video whose header still counts every frame, a
codec that is not the one info.json declares, NaN in observation.state, negative gf.mi; it caps repeated
findings, says where misplaced videos are, and names LeRobot's converter for a v2.1 dataset."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from fixtures.datasets import CONFIG, analyze, make_episode, spec, validated
from gfvla_conversion.check.validate import has_errors

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from gfvla_conversion.write.writer import EnrichedDatasetWriter

    out = tmp_path_factory.mktemp("damage") / "ds"
    with EnrichedDatasetWriter(out, spec(), engine_config=CONFIG) as w:
        for seed in (0, 1):
            ep = make_episode(seed)
            w.add_episode(ep, analyze(ep.tracks))
    assert validated(out) == [] and validated(out, deep=True) == []
    return out


@pytest.fixture
def copy(dataset, tmp_path):
    d = tmp_path / "copy"
    shutil.copytree(dataset, d)
    return d


def _video(root):
    return next((root / "videos").rglob("*.mp4"))


def _errors(findings, needle):
    return [f for f in findings if f.severity == "error" and needle in f.message]


def test_truncated_video_with_an_intact_header_is_caught(copy):
    import av

    path = _video(copy)
    # The header (moov) first, then cut the frame data: the header still says every frame is there.
    moved = path.with_name("faststart.mp4")
    with av.open(str(path)) as src, av.open(str(moved), "w", options={"movflags": "faststart"}) as dst:
        s = src.streams.video[0]
        o = dst.add_stream_from_template(s)
        for packet in src.demux(s):
            if packet.dts is None:
                continue
            packet.stream = o
            dst.mux(packet)
    data = moved.read_bytes()
    path.write_bytes(data[: int(len(data) * 0.55)])
    moved.unlink()
    with av.open(str(path)) as c:
        assert c.streams.video[0].frames == 80  # what the old check trusted
    quick = validated(copy)
    assert has_errors(quick)
    assert _errors(quick, "episode 1: its last frame")
    assert not _errors(quick, "episode 0: its first frame")
    deep = validated(copy, deep=True)
    assert _errors(deep, "episode 1:") and any("frames decode" in f.message for f in deep)


def test_codec_in_info_json_must_match_the_files(copy):
    info_path = copy / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    key = next(k for k, ft in info["features"].items() if ft["dtype"] == "video")
    assert info["features"][key]["info"]["video.codec"] == "h264"
    info["features"][key]["info"]["video.codec"] = "mpeg4"
    info_path.write_text(json.dumps(info))
    [f] = _errors(validated(copy), "declares video.codec")
    assert "holds h264" in f.message and "'mpeg4'" in f.message


def _rewrite(root, column, fn):
    f = next((root / "data").rglob("*.parquet"))
    t = pq.read_table(f)
    i = t.schema.get_field_index(column)
    typ = t.schema.field(i).type
    flat = t.column(column).combine_chunks().flatten().to_numpy(zero_copy_only=False).copy()
    width = len(flat) // t.num_rows
    x = flat.reshape(t.num_rows, width)
    fn(x)
    arr = (
        pa.FixedSizeListArray.from_arrays(pa.array(x.reshape(-1), typ.value_type), width)
        if pa.types.is_fixed_size_list(typ)
        else pa.array(list(x), typ)
    )
    pq.write_table(t.set_column(i, t.schema.field(i), arr), f)


def test_nan_in_observation_state_is_an_error(copy):
    def poison(x):
        x[45, 2] = np.nan

    _rewrite(copy, "observation.state", poison)
    [f] = _errors(validated(copy, check_videos=False), "observation.state is NaN")
    assert "episode 1 frame 5" in f.message and "left_z" in f.message


def test_negative_mi_is_an_error_but_the_sentinel_is_not(copy):
    def negative(x):
        assert (x == -1).any() or (x >= 0).all()  # the dataset itself holds only the sentinel or values >= 0
        x[3, 0] = -0.25

    _rewrite(copy, "gf.mi", negative)
    [f] = _errors(validated(copy, check_videos=False), "gf.mi holds")
    assert "-0.25" in f.message and "episode 0 frame 3" in f.message


def test_videos_in_the_wrong_folder_are_few_lines_with_the_likely_cause(copy):
    info = json.loads((copy / "meta" / "info.json").read_text())
    info["video_path"] = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    (copy / "videos").rename(copy / "video")
    findings = validated(copy)
    missing = [f for f in findings if "missing" in f.message]
    assert 1 <= len(missing) <= 6
    assert any("video/" in f.message and "video_path" in f.message for f in missing)


def test_many_missing_videos_are_capped_with_the_likely_cause(tmp_path):
    from gfvla_conversion.check.validate import _check_videos
    from gfvla_conversion.check.validate_findings import FindingLog

    n = 50
    template = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    info = {
        "fps": 10,
        "video_path": template,
        "features": {"observation.images.top": {"dtype": "video", "shape": [48, 64, 3]}},
    }
    eps = {"episode_index": np.arange(n), "length": np.full(n, 10)}
    for c, v in (
        ("chunk_index", np.zeros(n, int)),
        ("file_index", np.arange(n)),
        ("from_timestamp", np.zeros(n)),
        ("to_timestamp", np.ones(n)),
    ):
        eps[f"videos/observation.images.top/{c}"] = v
    for i in range(n):  # the files exist, one folder off
        f = tmp_path / template.replace("videos/", "video/", 1).format(
            video_key="observation.images.top", chunk_index=0, file_index=i
        )
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(b"")
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(json.dumps(info))
    rep = FindingLog()
    _check_videos(tmp_path, info, eps, rep)
    assert 2 <= len(rep.findings) <= 6
    summary = rep.findings[-1].message
    assert (
        "50 video files" in summary and "video/observation.images.top" in summary and "video_path" in summary
    )


def test_a_v21_dataset_names_lerobots_converter(copy):
    info_path = copy / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["codebase_version"] = "v2.1"
    info_path.write_text(json.dumps(info))
    findings = validated(copy)
    assert len(findings) == 1 and "convert_dataset_v21_to_v30" in findings[0].message
