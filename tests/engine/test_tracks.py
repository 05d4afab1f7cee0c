"""Tracks files: round trips, every refusal as one line naming file/entity/frame, masking, resampling, atomic writes."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import one_line_error
from scipy.spatial.transform import Rotation

from gfvla_data.errors import TracksError
from gfvla_data.tracks import (
    Entity,
    make_tracks,
    read_tracks,
    resample_tracks,
    tracks_from_frame,
    write_tracks,
)

FPS = 10.0
ENTS = [Entity("left_hand", "hand", "hand"), Entity("red_cube", "object", "cube")]


def table(frames: int = 12) -> pd.DataFrame:
    """A valid long-format table: a hand moving along x towards a resting cube, 10 fps."""
    rows = []
    for f in range(frames):
        rows.append(
            dict(
                frame_index=f,
                timestamp=f / FPS,
                entity="left_hand",
                kind="hand",
                label="hand",
                x=-0.3 + 0.02 * f,
                y=0.1,
                z=0.15,
                roll=0.0,
                pitch=0.0,
                yaw=0.1 * f,
            )
        )
        rows.append(
            dict(
                frame_index=f,
                timestamp=f / FPS,
                entity="red_cube",
                kind="object",
                label="cube",
                x=0.1,
                y=0.05,
                z=0.025,
                roll=0.0,
                pitch=0.0,
                yaw=0.3,
            )
        )
    return pd.DataFrame(rows)


def row_of(df: pd.DataFrame, frame: int, entity: str) -> int:
    return int(
        np.flatnonzero((df["frame_index"] == frame).to_numpy() & (df["entity"] == entity).to_numpy())[0]
    )


def refuses(df_or_path, *needles) -> str:
    """The table (or file) is refused with a one-line TracksError containing every needle."""
    if isinstance(df_or_path, pd.DataFrame):
        return one_line_error(
            TracksError, lambda: tracks_from_frame(df_or_path, source="demo.parquet"), *needles
        )
    return one_line_error(TracksError, lambda: read_tracks(df_or_path), *needles)


def sample_tracks(t0: float = 0.0) -> "Tracks":  # noqa: F821
    rng = np.random.default_rng(3)
    pos = rng.uniform(-0.4, 0.4, (15, 2, 3))
    ori = rng.uniform(-np.pi, np.pi, (15, 2, 3))
    valid = np.ones((15, 2), dtype=bool)
    valid[[2, 7, 8], 1] = False
    valid[4, 0] = False
    return make_tracks(ENTS, pos, 15.0, orientation=ori, valid=valid, t0=t0)


# ------------------------------------------------------------------------------------------------------------
# Round trips


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_round_trip(tmp_path, suffix):
    t = sample_tracks()
    path = tmp_path / f"tracks{suffix}"
    write_tracks(t, path)
    back = read_tracks(path)
    assert back.entities == t.entities
    assert back.source == str(path)
    np.testing.assert_array_equal(back.frame_index, t.frame_index)
    np.testing.assert_array_equal(back.valid, t.valid)
    assert not back.valid[4, 0] and not back.valid[7, 1]
    assert np.isnan(back.position[~back.valid]).all() and np.isnan(back.orientation[~back.valid]).all()
    # Parquet keeps float64 bit for bit; CSV goes through decimal text.
    tol = 0.0 if suffix == ".parquet" else 1e-12
    np.testing.assert_allclose(back.timestamp, t.timestamp, rtol=0, atol=tol)
    np.testing.assert_allclose(back.position[back.valid], t.position[t.valid], rtol=0, atol=tol)
    np.testing.assert_allclose(back.orientation[back.valid], t.orientation[t.valid], rtol=0, atol=tol)
    assert back.fps == pytest.approx(15.0, rel=1e-9)


def test_round_trip_keeps_offset_and_confidence(tmp_path):
    t = sample_tracks(t0=12.5)
    t.confidence = np.linspace(0.0, 1.0, 30).reshape(15, 2)
    write_tracks(t, tmp_path / "t.parquet")
    back = read_tracks(tmp_path / "t.parquet")
    np.testing.assert_array_equal(back.timestamp, t.timestamp)
    np.testing.assert_array_equal(back.confidence, t.confidence)


def test_csv_valid_column_as_text_and_numbers():
    df = table()
    df["valid"] = ["true", "1"] * 6 + ["0", "FALSE"] * 6
    t = tracks_from_frame(df)
    assert t.valid[:6].all() and not t.valid[6:].any()
    df["valid"] = ["yes"] * len(df)
    refuses(df, "valid must be true/false", "'left_hand'", "frame 0")


# ------------------------------------------------------------------------------------------------------------
# Refusals


def test_missing_columns():
    msg = refuses(
        table().drop(columns=["yaw", "kind"]), "demo.parquet", "missing column(s)", "'kind'", "'yaw'"
    )
    assert "frame_index" in msg  # lists what a tracks file needs


def test_nan_and_inf_pose_in_valid_row():
    df = table()
    df.loc[row_of(df, 5, "red_cube"), "pitch"] = np.nan
    refuses(df, "demo.parquet", "'red_cube'", "frame 5", "pitch", "valid=false")
    df = table()
    df.loc[row_of(df, 3, "left_hand"), "y"] = np.inf
    refuses(df, "'left_hand'", "frame 3", "y is NaN/inf")


def test_duplicated_rows():
    df = table()
    df = pd.concat([df, df.iloc[[row_of(df, 4, "red_cube")]]], ignore_index=True)
    refuses(df, "demo.parquet", "'red_cube'", "frame 4", "duplicated")


def test_timestamps_not_increasing():
    df = table()
    df.loc[df["frame_index"] == 6, "timestamp"] = 0.45  # frame 6 before frame 5 (0.5 s)
    refuses(df, "demo.parquet", "frame 6", "not after frame 5")


def test_rows_of_one_frame_disagree_on_time():
    df = table()
    df.loc[row_of(df, 7, "red_cube"), "timestamp"] = 0.71
    refuses(df, "'red_cube'", "frame 7", "share one timestamp")


def test_variable_frame_rate_and_timestamp_gap():
    df = table()
    later = df["frame_index"] >= 8
    df.loc[later, "timestamp"] += 0.25  # a pause in the recording: frame 8 comes 0.35 s after frame 7
    refuses(df, "demo.parquet", "frame 8", "variable frame rate", "resample")
    df = table()
    df["timestamp"] = (df["frame_index"] * 0.1) ** 1.2  # steadily slowing clock
    refuses(df, "variable frame rate")


def test_frame_rate_jitter_within_tolerance_is_accepted():
    df = table()
    jitter = np.where(df["frame_index"] % 2 == 1, 0.002, 0.0)  # 2 % of a 0.1 s period
    df["timestamp"] = df["timestamp"] + jitter
    t = tracks_from_frame(df)
    assert t.fps == pytest.approx(10.0, rel=0.03)
    np.testing.assert_array_equal(t.timestamp, df["timestamp"].to_numpy()[::2])  # recorded times kept


def test_unknown_kind():
    df = table()
    df.loc[df["entity"] == "red_cube", "kind"] = "robot"
    refuses(df, "demo.parquet", "'red_cube'", "frame 0", "unknown kind 'robot'")


def test_kind_or_label_change():
    df = table()
    df.loc[row_of(df, 9, "red_cube"), "label"] = "cuboid"
    refuses(df, "demo.parquet", "'red_cube'", "frame 9", "object/cube to object/cuboid")
    df = table()
    df.loc[row_of(df, 2, "left_hand"), "kind"] = "object"
    refuses(df, "'left_hand'", "frame 2", "kind/label change")


def test_millimetres_as_metres():
    df = table()
    df[["x", "y", "z"]] *= 1000.0
    refuses(df, "demo.parquet", "'left_hand'", "frame", "metres", "divide by 1000")


def test_one_static_entity_far_away_in_millimetres():
    df = table()
    cube = df["entity"] == "red_cube"
    df.loc[cube, ["x", "y", "z"]] = [
        1000.0,
        500.0,
        25.0,
    ]  # does not move, so only its magnitude gives it away
    refuses(df, "'red_cube'", "frame 0", "divide by 1000")


def test_degrees_as_radians():
    df = table()
    df.loc[df["entity"] == "red_cube", "yaw"] = 90.0
    refuses(df, "demo.parquet", "'red_cube'", "frame 0", "radians", "pi/180")


def test_large_but_real_angles_and_positions_accepted():
    df = table()
    df.loc[df["entity"] == "left_hand", "yaw"] = np.linspace(-3 * np.pi, 3 * np.pi, 12)  # unwrapped yaw
    df.loc[df["entity"] == "left_hand", "x"] = np.linspace(-5.0, 5.0, 12)  # a 10 m workcell
    t = tracks_from_frame(df)
    assert t.valid.all()


def test_empty_file(tmp_path):
    p = tmp_path / "empty.csv"
    p.write_text("")
    refuses(p, str(p), "cannot be read as csv")
    p = tmp_path / "header_only.csv"
    table().iloc[:0].to_csv(p, index=False)
    refuses(p, str(p), "has no rows")
    p = tmp_path / "no_rows.parquet"
    table().iloc[:0].to_parquet(p, index=False)
    refuses(p, str(p), "has no rows")


def test_unreadable_and_missing_files(tmp_path):
    p = tmp_path / "garbage.parquet"
    p.write_bytes(b"PAR1 this is not parquet at all" * 10)
    msg = refuses(p, str(p), "cannot be read as parquet", "re-export")
    good = tmp_path / "good.parquet"
    write_tracks(sample_tracks(), good)
    cut = tmp_path / "cut.parquet"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    refuses(cut, str(cut), "cannot be read as parquet")
    refuses(tmp_path / "absent.csv", "absent.csv", "no such file")
    assert "Traceback" not in msg


def test_unknown_suffix(tmp_path):
    p = tmp_path / "tracks.json"
    p.write_text("{}")
    refuses(p, str(p), "unknown tracks format '.json'")
    with pytest.raises(TracksError, match="unknown tracks format '.xlsx'"):
        write_tracks(sample_tracks(), tmp_path / "t.xlsx")
    assert list(tmp_path.iterdir()) == [p]


def test_non_numeric_frame_index_and_nan_timestamp():
    df = table()
    df["frame_index"] = df["frame_index"].astype(object)
    df.loc[3, "frame_index"] = "three"
    refuses(df, "frame_index and timestamp must be numeric")
    df = table()
    df.loc[row_of(df, 4, "left_hand"), "timestamp"] = np.nan
    refuses(df, "'left_hand'", "frame 4", "timestamp is NaN/inf")
    df = table()
    df["frame_index"] = df["frame_index"] + 0.5
    refuses(df, "whole numbers")


# ------------------------------------------------------------------------------------------------------------
# Masking


def test_invalid_rows_masked_even_with_nan_pose():
    df = table()
    df["valid"] = True
    r = row_of(df, 5, "red_cube")
    df.loc[r, ["x", "y", "z", "roll", "pitch", "yaw"]] = np.nan
    df.loc[r, "valid"] = False
    r2 = row_of(df, 6, "left_hand")  # valid=false with a pose given: still masked, the pose is dropped
    df.loc[r2, "valid"] = False
    t = tracks_from_frame(df)
    assert t.num_frames == 12
    assert not t.valid[5, 1] and not t.valid[6, 0]
    assert t.valid.sum() == 22
    assert np.isnan(t.position[5, 1]).all() and np.isnan(t.orientation[6, 0]).all()
    np.testing.assert_array_equal(t.position[7, 0], [-0.3 + 0.14, 0.1, 0.15])


def test_invalid_rows_ignored_by_unit_checks():
    df = table()
    df["valid"] = True
    r = row_of(df, 2, "red_cube")
    df.loc[r, ["x", "yaw"]] = [5000.0, 180.0]  # garbage in an undetected row
    df.loc[r, "valid"] = False
    assert not tracks_from_frame(df).valid[2, 1]


def test_missing_frame_of_one_entity_is_masked_not_invented():
    df = table()
    df = df.drop(index=[row_of(df, 4, "red_cube"), row_of(df, 5, "red_cube")]).reset_index(drop=True)
    t = tracks_from_frame(df)
    assert t.num_frames == 12 and t.valid[:, 0].all()
    assert t.valid[:, 1].tolist() == [True] * 4 + [False] * 2 + [True] * 6
    assert np.isnan(t.position[4:6, 1]).all()


def test_frame_missing_for_every_entity_is_a_masked_grid_frame():
    df = table()
    df = df[df["frame_index"] != 6].reset_index(drop=True)
    t = tracks_from_frame(df)
    assert t.frame_index.tolist() == list(range(12))
    assert not t.valid[6].any() and t.valid[[5, 7]].all()
    assert t.timestamp[6] == pytest.approx(0.6, abs=1e-12)
    assert t.fps == pytest.approx(10.0)


def test_rows_in_any_order():
    df = table().sample(frac=1.0, random_state=0).reset_index(drop=True)
    t = tracks_from_frame(df)
    ref = tracks_from_frame(table())
    assert {e.name for e in t.entities} == {"left_hand", "red_cube"}
    j = t.entity_index("left_hand")
    np.testing.assert_array_equal(t.position[:, j], ref.position[:, 0])
    np.testing.assert_array_equal(t.timestamp, ref.timestamp)
    with pytest.raises(TracksError, match="no entity named 'blue'"):
        t.entity_index("blue")


# ------------------------------------------------------------------------------------------------------------
# Resampling


def test_resample_linear_motion_is_exact():
    # 10 fps, constant velocity; resampled at 25 fps every grid point lies on the line.
    n = 21
    ts = np.arange(n) / 10.0
    pos = np.zeros((n, 1, 3))
    pos[:, 0] = np.stack([0.1 + 0.3 * ts, -0.2 * ts, 0.05 + 0.0 * ts], axis=1)
    t = make_tracks(ENTS[:1], pos, 10.0)
    r = resample_tracks(t, 25.0)
    assert r.num_frames == 51 and r.fps == 25.0 and r.valid.all()
    g = r.timestamp
    np.testing.assert_allclose(r.position[:, 0, 0], 0.1 + 0.3 * g, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.position[:, 0, 1], -0.2 * g, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.position[:, 0, 2], 0.05, rtol=0, atol=1e-12)


def test_resample_timestamps_are_frame_index_over_fps():
    t = sample_tracks()
    for fps in (7.0, 30.0, 29.97):
        r = resample_tracks(t, fps)
        np.testing.assert_array_equal(r.frame_index, np.arange(r.num_frames))
        np.testing.assert_array_equal(r.timestamp, r.frame_index / fps)  # exactly, no accumulated steps
        assert r.timestamp[-1] <= t.timestamp[-1] + 1e-9 < r.timestamp[-1] + 1 / fps


def test_resample_slerps_yaw_across_pi():
    # Yaw turns steadily 2.6 -> 3.4 rad; stored wrapped, so it jumps from +pi to -pi. Slerp takes the short way.
    n = 9
    yaw_true = 2.6 + 0.1 * np.arange(n)
    ori = np.zeros((n, 1, 3))
    ori[:, 0, 2] = np.angle(np.exp(1j * yaw_true))
    t = make_tracks(ENTS[1:], np.zeros((n, 1, 3)), 10.0, orientation=ori)
    r = resample_tracks(t, 20.0)
    assert r.num_frames == 17 and r.valid.all()
    want = 2.6 + 1.0 * r.timestamp  # 0.1 rad per 0.1 s
    got = r.orientation[:, 0, 2]
    np.testing.assert_allclose(np.angle(np.exp(1j * (got - want))), 0.0, atol=1e-9)
    np.testing.assert_allclose(r.orientation[:, 0, :2], 0.0, atol=1e-9)
    # The midpoint between 3.1 and 3.2 rad (stored as 3.1 and -3.083) is 3.15, not the Euler average ~0.


def test_resample_slerp_on_a_tilted_rotation():
    # A fixed roll plus a yaw ramp: slerp between neighbours must equal the exact rotation at the midpoints.
    n = 5
    yaw = 0.2 * np.arange(n)
    ori = np.zeros((n, 1, 3))
    ori[:, 0, 0] = 0.5
    ori[:, 0, 2] = yaw
    t = make_tracks(ENTS[1:], np.zeros((n, 1, 3)), 10.0, orientation=ori)
    r = resample_tracks(t, 20.0)
    rots = Rotation.from_euler("xyz", ori[:, 0])
    for k in range(n - 1):
        rel = (rots[k].inv() * rots[k + 1]).as_rotvec()
        mid = rots[k] * Rotation.from_rotvec(rel / 2)
        got = Rotation.from_euler("xyz", r.orientation[2 * k + 1, 0])
        assert (got.inv() * mid).magnitude() < 1e-9


def test_resample_never_bridges_a_long_gap():
    # Valid 0..0.9 s, undetected 1.0..1.9 s, valid again 2.0..2.9 s (10 fps); resample at 40 fps, max gap 0.25 s.
    n = 30
    ts = np.arange(n) / 10.0
    pos = np.zeros((n, 1, 3))
    pos[:, 0, 0] = ts
    valid = np.ones((n, 1), dtype=bool)
    valid[10:20] = False
    t = make_tracks(ENTS[:1], pos, 10.0, valid=valid)
    r = resample_tracks(t, 40.0, max_gap_s=0.25)
    g = r.timestamp
    inside_gap = (g > 0.9 + 1e-9) & (g < 2.0 - 1e-9)
    assert inside_gap.sum() == 43
    assert not r.valid[inside_gap, 0].any()
    assert np.isnan(r.position[inside_gap]).all() and np.isnan(r.orientation[inside_gap]).all()
    assert r.valid[~inside_gap, 0].all(), g[~inside_gap & ~r.valid[:, 0]]  # real samples on both sides kept
    np.testing.assert_allclose(r.position[~inside_gap, 0, 0], g[~inside_gap], atol=1e-12)
    # A short dropout (one frame) is bridged by interpolation.
    valid[:] = True
    valid[5] = False
    r = resample_tracks(make_tracks(ENTS[:1], pos, 10.0, valid=valid), 40.0, max_gap_s=0.25)
    assert r.valid.all()
    np.testing.assert_allclose(r.position[:, 0, 0], r.timestamp, atol=1e-12)


def test_resample_at_the_same_rate_keeps_every_real_sample():
    # Same fps in and out: the mask and the poses come back unchanged, both edges of a long gap included.
    rng = np.random.default_rng(5)
    valid = np.ones((15, 2), dtype=bool)
    valid[3:9, 0] = False  # 0.47 s undetected, longer than max_gap
    valid[1:6, 1] = False  # an isolated first sample, then a gap
    t = make_tracks(ENTS, rng.uniform(-0.3, 0.3, (15, 2, 3)), 15.0, valid=valid)
    r = resample_tracks(t, 15.0, max_gap_s=0.25)
    np.testing.assert_array_equal(r.valid, valid)
    np.testing.assert_allclose(r.position[valid], t.position[valid], rtol=0, atol=1e-12)


def test_resample_outside_an_entitys_span_is_masked():
    n = 20
    valid = np.ones((n, 2), dtype=bool)
    valid[:5, 1] = False  # cube first seen at 0.5 s
    valid[15:, 1] = False  # and last at 1.4 s
    t = make_tracks(ENTS, np.zeros((n, 2, 3)), 10.0, valid=valid)
    r = resample_tracks(t, 20.0)
    g = r.timestamp
    assert r.valid[:, 0].all()
    expect = (g >= 0.5 - 1e-9) & (g <= 1.4 + 1e-9)
    np.testing.assert_array_equal(r.valid[:, 1], expect)


def test_resample_refuses_nonpositive_fps():
    with pytest.raises(TracksError, match="fps must be positive"):
        resample_tracks(sample_tracks(), 0.0)


# ------------------------------------------------------------------------------------------------------------
# Atomic writes


@pytest.mark.parametrize("suffix,method", [(".parquet", "to_parquet"), (".csv", "to_csv")])
def test_write_is_atomic(tmp_path, monkeypatch, suffix, method):
    path = tmp_path / f"tracks{suffix}"
    write_tracks(sample_tracks(), path)
    before = path.read_bytes()

    def broken(self, target, *a, **k):  # the disk fills up half-way through the write
        Path(target).write_bytes(b"half a file")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pd.DataFrame, method, broken)
    other = make_tracks(ENTS, np.ones((3, 2, 3)), 30.0)
    with pytest.raises(OSError):
        write_tracks(other, path)
    with pytest.raises(OSError):
        write_tracks(other, tmp_path / f"new{suffix}")
    assert path.read_bytes() == before  # the old file is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no partial or new file left behind
