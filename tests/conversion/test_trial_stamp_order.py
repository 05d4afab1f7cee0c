"""Header stamps that step back within --stamp-tolerance are put in stamp order, counted in the provenance and the
report; further back (or a clock reset) is one refusal line; a bag already in stamp order converts as before."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import one_line_error

import fixtures.bagmaker as bm
from fixtures.cli import cli
from fixtures.sources import TOPIC_MAP
from gfvla_conversion.common.errors import ConversionError
from gfvla_conversion.readers import trials
from gfvla_conversion.readers.stamps import (
    DEFAULT_STAMP_TOLERANCE_S,
    IN_ORDER,
    StampOrder,
    StepBack,
    stamp_order,
)
from gfvla_conversion.readers.trials import read_trial
from gfvla_data.errors import GfvlaError

pytestmark = pytest.mark.timeout(300)

MS = 1_000_000


def _late(topic_delays: dict[str, dict[int, int]]):
    """A bag-maker mutation: message k of a topic is logged `delay` ns late; its header stamp is unchanged, so
    in log order it comes after messages with later stamps (what several publishing threads do)."""

    def mutate(topic, k, t_ns, msg):
        return t_ns + topic_delays.get(topic, {}).get(k, 0), msg

    return mutate


# 100 Hz poses (+-1 ms jitter) logged 15 ms late (one period back) and 25 ms late (two periods back), a 30 Hz
# camera frame (+-3 ms) 40 ms late, a 100 Hz gripper state, a 30 Hz object pose (+-2 ms): every kind of stream
# the reader aligns, each message one or two neighbours out of log order whatever the jitter.
JITTER = {
    "/left_arm/ee_pose": {40: 15 * MS, 90: 25 * MS},
    "/right_arm/ee_pose": {7: 15 * MS},
    "/grippers/joint_states": {120: 15 * MS},
    "/camera/top/image_raw/compressed": {20: 40 * MS},
    "/objects/block_a/pose": {10: 45 * MS},
}
REORDERED = 6
LATE = {"/left_arm/ee_pose": {30: 75 * MS}}  # 70 +- 2 ms behind: beyond the default tolerance


def _bags(tmp_path: Path) -> tuple[Path, Path]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    return (
        bm.write_trial(tmp_path / "sorted.mcap"),
        bm.write_trial(tmp_path / "jittered.mcap", mutate=_late(JITTER)),
    )


def _same_episode(a, b) -> None:
    assert np.array_equal(a.timestamps, b.timestamps)
    assert np.array_equal(a.state, b.state) and np.array_equal(a.action, b.action)
    assert np.array_equal(a.tracks.position, b.tracks.position, equal_nan=True)
    assert np.array_equal(a.tracks.orientation, b.tracks.orientation, equal_nan=True)
    assert np.array_equal(a.tracks.valid, b.tracks.valid)
    assert a.cameras.keys() == b.cameras.keys()
    for cam in a.cameras:
        fa, fb = list(a.cameras[cam]), list(b.cameras[cam])
        assert len(fa) == len(fb) and all(np.array_equal(x, y) for x, y in zip(fa, fb)), cam
    assert [x.__dict__ for x in a.alignment] == [x.__dict__ for x in b.alignment]


# ---- the order of one stream


def test_a_stream_in_order_is_left_as_it_is():
    assert stamp_order(np.array([1, 2, 5, 9]), 0.05) is IN_ORDER
    assert stamp_order(np.array([], dtype=np.int64), 0.05) is IN_ORDER


def test_a_swap_within_the_tolerance_is_put_in_stamp_order():
    ts = np.array([0, 10, 20, 18, 30, 40, 39, 38, 50]) * MS
    o = stamp_order(ts, 0.005)
    assert isinstance(o, StampOrder) and o.changed
    assert ts[o.keep].tolist() == sorted(ts.tolist())
    assert o.reordered == 3 and o.largest_step_back_s == pytest.approx(0.002) and o.duplicates == 0


def test_a_repeated_stamp_keeps_the_first_logged_message():
    ts = np.array([0, 10, 10, 20, 10]) * MS
    o = stamp_order(ts, 0.05)
    assert o.keep.tolist() == [0, 1, 3] and o.duplicates == 2 and o.reordered == 1
    assert o.to_dict(0.05) == {
        "reordered": 1,
        "largest_step_back_s": 0.01,
        "duplicates_dropped": 2,
        "tolerance_s": 0.05,
    }


def test_a_step_back_beyond_the_tolerance_names_the_message_and_the_one_ahead():
    ts = np.array([0, 10, 20, 30, 12, 40]) * MS
    back = stamp_order(ts, 0.015)
    assert back == StepBack(index=4, ahead=3, step_back_s=pytest.approx(0.018))
    assert isinstance(stamp_order(ts, 0.018), StampOrder)  # at the tolerance: still reordered
    assert isinstance(stamp_order(ts, 0.0), StepBack)  # 0: nothing may step back


# ---- one bag


def test_a_bag_with_stamps_swapped_within_the_tolerance_reads_as_the_sorted_bag(tmp_path):
    sorted_bag, jittered = _bags(tmp_path)
    a, b = read_trial(sorted_bag, TOPIC_MAP, 5), read_trial(jittered, TOPIC_MAP, 5)
    _same_episode(a, b)
    assert "stamp_order" not in a.metadata
    got = b.metadata["stamp_order"]
    assert sorted(got) == sorted(JITTER)
    assert got["/left_arm/ee_pose"]["reordered"] == 2  # 40 one period behind 41, 90 two behind 92
    assert got["/left_arm/ee_pose"]["largest_step_back_s"] == pytest.approx(0.02, abs=0.0021)
    assert sum(v["reordered"] for v in got.values()) == REORDERED
    assert got["/camera/top/image_raw/compressed"]["reordered"] == 1
    assert all(
        v["duplicates_dropped"] == 0 and v["tolerance_s"] == DEFAULT_STAMP_TOLERANCE_S for v in got.values()
    )


def test_camera_frames_read_again_from_the_bag_follow_the_stamp_order(tmp_path, monkeypatch):
    """Without the kept images (raw images, or a bag over the cap) the frames come from a second pass in log
    order; a frame picked out of log order is held until its turn."""
    sorted_bag, jittered = _bags(tmp_path)
    monkeypatch.setattr(trials, "KEEP_COMPRESSED_BYTES", 0)
    a, b = read_trial(sorted_bag, TOPIC_MAP, 30), read_trial(jittered, TOPIC_MAP, 30)  # every frame
    assert a.cameras["top"].kept is None and b.cameras["top"].kept is None
    assert not np.all(np.diff(b.cameras["top"].indices) > 0)  # frame 20 is a later message in log order
    _same_episode(a, b)


def test_a_repeated_stamp_keeps_one_message_and_says_so(tmp_path):
    seen = {}

    def repeat(k, t, msg):
        if k == 30:
            seen["stamp"] = dict(msg["header"]["stamp"])
        if k == 31:  # a driver that stamps message 31 with message 30's time
            msg["header"]["stamp"] = dict(seen["stamp"])
        return t, msg

    bag = bm.write_trial(tmp_path / "dup.mcap", mutate=bm.edit("/right_arm/ee_pose", repeat))
    ep = read_trial(bag, TOPIC_MAP, 5)
    assert ep.metadata["stamp_order"]["/right_arm/ee_pose"]["duplicates_dropped"] == 1
    assert ep.metadata["stamp_order"]["/right_arm/ee_pose"]["reordered"] == 0


def test_a_step_back_beyond_the_tolerance_is_refused_in_one_line(tmp_path):
    # logged 75 ms late: after messages 31-37 (70 +- 2 ms later), so message 37 of the log order
    bag = bm.write_trial(tmp_path / "late.mcap", mutate=_late(LATE))
    msg = one_line_error(
        ConversionError,
        lambda: read_trial(bag, TOPIC_MAP, 5),
        str(bag),
        "/left_arm/ee_pose",
        "header stamp of message 37",
        "is not after message 36",
        "beyond the stamp tolerance of 0.05 s",
        "--stamp-tolerance",
    )
    assert "clock reset" not in msg
    assert "stamp_order" in read_trial(bag, TOPIC_MAP, 5, stamp_tolerance_s=0.1).metadata


def test_a_clock_reset_is_refused_whatever_the_tolerance_allows(tmp_path):
    def reset(k, t, msg):
        if k >= 60:  # the publisher's clock jumps back 5 s
            msg["header"]["stamp"] = bm._stamp(t - 5_000 * MS)
        return t, msg

    bag = bm.write_trial(tmp_path / "reset.mcap", mutate=bm.edit("/grippers/joint_states", reset))
    one_line_error(
        ConversionError,
        lambda: read_trial(bag, TOPIC_MAP, 5),
        "/grippers/joint_states",
        "message 60",
        "(a clock reset?)",
        "fix the publisher's clock",
    )


# ---- the command


def _convert(bags: Path, out: Path, *options) -> dict:
    cli("convert", "trials", bags, "--out", out, "--map", TOPIC_MAP, "--fps", "5", "--no-progress", *options)
    return json.loads(out.with_name(out.name + ".report.json").read_text())


def _table(root: Path):
    [f] = sorted((root / "data").rglob("*.parquet"))
    return pq.read_table(f)


def _provenance(root: Path) -> dict:
    return json.loads(_table(root).column("gf.provenance")[0].as_py())


def _frames(root: Path) -> list[np.ndarray]:
    import av

    [f] = sorted((root / "videos" / "observation.images.top").rglob("*.mp4"))
    with av.open(str(f)) as c:
        return [fr.to_ndarray(format="rgb24") for fr in c.decode(video=0)]


def test_converting_a_jittered_bag_gives_the_sorted_bags_dataset_and_a_warning(tmp_path, capsys):
    sorted_bag, jittered = _bags(tmp_path / "src")
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    sorted_bag.rename(tmp_path / "a" / "t.mcap"), jittered.rename(tmp_path / "b" / "t.mcap")
    rep_a = _convert(tmp_path / "a", tmp_path / "ds_a")
    capsys.readouterr()
    rep_b = _convert(tmp_path / "b", tmp_path / "ds_b")
    err = capsys.readouterr().err
    a, b = _table(tmp_path / "ds_a"), _table(tmp_path / "ds_b")
    keep = [c for c in a.column_names if c not in ("gf.provenance", "gf.source_sha256")]
    assert a.select(keep).equals(b.select(keep))
    fa, fb = _frames(tmp_path / "ds_a"), _frames(tmp_path / "ds_b")
    assert len(fa) == len(fb) and all(np.array_equal(x, y) for x, y in zip(fa, fb))
    pa, pb = _provenance(tmp_path / "ds_a"), _provenance(tmp_path / "ds_b")
    stamp = pb["metadata"].pop("stamp_order")
    for p in (pa, pb):
        p.pop("source"), p.pop("source_sha256")
    assert pa == pb and sorted(stamp) == sorted(JITTER)
    assert rep_a["stamp_order"] == [] and rep_a["skipped"] == []
    assert {r["topic"] for r in rep_b["stamp_order"]} == set(JITTER) and rep_b["episodes"] == 1
    [line] = [x for x in err.splitlines() if "header stamps out of log order" in x]
    worst = max(r["largest_step_back_s"] for r in rep_b["stamp_order"])
    assert line.startswith("warning: header stamps out of log order in 1 of 1 episode(s): ")
    assert f"{REORDERED} message(s) put back in stamp order" in line and f"{1e3 * worst:.3f} ms back" in line


def test_a_bag_in_stamp_order_converts_as_without_reordering(tmp_path):
    """The reordering never touches a bag whose stamps increase: every file of its dataset is byte for byte the
    one converted with --stamp-tolerance 0 (which reorders nothing), and its provenance has no stamp_order."""
    sorted_bag, _ = _bags(tmp_path / "src")
    rep = _convert(sorted_bag, tmp_path / "ds")
    rep0 = _convert(sorted_bag, tmp_path / "ds0", "--stamp-tolerance", "0")
    assert rep["stamp_order"] == rep0["stamp_order"] == []
    files = sorted(f.relative_to(tmp_path / "ds") for f in (tmp_path / "ds").rglob("*") if f.is_file())
    assert files == sorted(
        f.relative_to(tmp_path / "ds0") for f in (tmp_path / "ds0").rglob("*") if f.is_file()
    )
    for f in files:
        assert (tmp_path / "ds" / f).read_bytes() == (tmp_path / "ds0" / f).read_bytes(), f
    assert "stamp_order" not in _provenance(tmp_path / "ds")["metadata"]


@pytest.mark.slow
def test_the_tolerance_reaches_the_workers_and_a_skip_is_warned_about(tmp_path, capsys):
    """Two workers (datatrove's local executor: each reads the run spec) and a tolerance of 0.1 s: the bag 70 ms
    behind converts; with the default it is skipped, and the last line says how many sources were lost."""
    src = tmp_path / "bags"
    src.mkdir()
    bm.write_trial(src / "t0.mcap")
    bm.write_trial(src / "t1.mcap", mutate=_late(LATE))
    rep = _convert(
        src, tmp_path / "ds", "--stamp-tolerance", "0.1", "--workers", "2", "--chunk-episodes", "1"
    )
    spec_reader = rep["episodes"], [r["index"] for r in rep["stamp_order"]]
    assert spec_reader == (2, [1])
    capsys.readouterr()
    rep = _convert(src, tmp_path / "ds_default")
    err = capsys.readouterr().err.strip().splitlines()
    assert rep["episodes"] == 1 and [s["index"] for s in rep["skipped"]] == [1]
    assert "beyond the stamp tolerance" in rep["skipped"][0]["error"]
    assert err[-1].startswith("warning: 1 of 2 source(s) skipped (50.0 %)"), err


def test_a_negative_tolerance_is_refused_in_one_line(tmp_path):
    bag = bm.write_trial(tmp_path / "t.mcap")
    with pytest.raises(GfvlaError) as info:
        _convert(bag, tmp_path / "ds", "--stamp-tolerance", "-0.01")
    assert "--stamp-tolerance -0.01: must be 0 or more seconds" in str(info.value)
    assert "\n" not in str(info.value) and not (tmp_path / "ds").exists()
