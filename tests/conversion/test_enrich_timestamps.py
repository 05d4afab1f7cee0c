"""Two one-line refusals that were wrong: `gfvla enrich` on tracks that carry the dataset's own float32
timestamps (30.000029 fps: resampling dropped the last frame), and a camera topic mapped to a message of
another type (an internal AttributeError from the pre-scan)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from conftest import one_line_error

import fixtures.bagmaker as bm
from fixtures.cli import cli
from fixtures.datasets import H, W, carry_tracks
from fixtures.sources import TOPIC_MAP
from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import make_tracks, write_tracks

pytestmark = pytest.mark.timeout(180)
FPS = 30
T = 40  # at 30 fps, float32 timestamps put these 40 frames at 30.0000018 fps: resampled, 39 frames remained


def test_enrich_takes_tracks_on_the_datasets_float32_timestamps(tmp_path):
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets import LeRobotDataset

    feats = {
        "observation.state": {"dtype": "float32", "shape": (2,), "names": ["a", "b"]},
        "action": {"dtype": "float32", "shape": (2,), "names": ["a", "b"]},
        "observation.images.front": {
            "dtype": "video",
            "shape": (H, W, 3),
            "names": ["height", "width", "channels"],
        },
    }
    ds = LeRobotDataset.create(
        "local/rec",
        fps=FPS,
        features=feats,
        root=tmp_path / "rec",
        use_videos=True,
        rgb_encoder=RGBEncoderConfig(vcodec="h264", preset="ultrafast"),
    )
    rng = np.random.default_rng(0)
    for _ in range(T):
        ds.add_frame(
            {
                "observation.state": rng.random(2, dtype=np.float32),
                "action": rng.random(2, dtype=np.float32),
                "observation.images.front": rng.integers(0, 255, (H, W, 3), dtype=np.uint8),
                "task": "put the red cube by the blue cube",
            }
        )
    ds.save_episode()
    ds.finalize()
    stamps = pq.read_table(next((tmp_path / "rec" / "data").rglob("*.parquet")), columns=["timestamp"])
    stamps = stamps.column("timestamp").to_numpy()
    assert stamps.dtype == np.float32
    c = carry_tracks()
    tracks = make_tracks(c.entities, c.position, FPS, orientation=c.orientation)
    (tmp_path / "tracks").mkdir()
    f = tmp_path / "tracks" / "episode_000000.parquet"
    write_tracks(tracks, f)
    df = pd.read_parquet(f)
    df["timestamp"] = stamps[df["frame_index"].to_numpy()].astype(np.float64)  # the dataset's own times
    df.to_parquet(f)
    (tmp_path / "roster.yaml").write_text(
        "entities:\n  hands: [{name: left_hand}, {name: right_hand}]\n"
        "  objects: [{name: red_cube}, {name: blue_cube}]\n"
    )
    out = tmp_path / "enriched"
    _, rc = cli(
        "enrich",
        tmp_path / "rec",
        "--tracks",
        tmp_path / "tracks",
        "--out",
        out,
        "--entities",
        tmp_path / "roster.yaml",
    )
    assert rc == 0
    assert LeRobotDataset("local/enriched", root=out, video_backend="pyav").meta.total_frames == T


def test_a_camera_topic_of_the_wrong_type_is_one_line(tmp_path):
    def camera_as_string(topic, k, t_ns, msg):
        if topic == "/camera/top/image_raw/compressed":
            return None  # replaced below by a String topic of the same name
        return t_ns, msg

    msgs = bm.trial_messages(1.0, mutate=camera_as_string)
    msgs += [
        (
            "/camera/top/image_raw/compressed",
            "std_msgs/msg/String",
            bm.T0_NS + k * 33_000_000,
            {"data": "not an image"},
        )
        for k in range(30)
    ]
    msgs.sort(key=lambda m: m[2])
    bags = tmp_path / "bags"
    bags.mkdir()
    bm.write_mcap(bags / "t.mcap", msgs)
    msg = one_line_error(
        GfvlaError,
        lambda: cli(
            "convert",
            "trials",
            bags,
            "--out",
            tmp_path / "ds",
            "--map",
            TOPIC_MAP,
            "--no-progress",
            "--on-error",
            "fail",
        ),
        "/camera/top/image_raw/compressed is std_msgs/msg/String",
        "sensor_msgs/msg/CompressedImage",
    )
    assert msg.count(str(bags / "t.mcap")) == 1  # the path once, not "X: X: ..."


def test_score_on_a_dataset_without_gfvla_columns_is_one_line(tmp_path):
    import json

    from gfvla_conversion.check.quality import score_dataset

    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(
        json.dumps({"fps": 30, "features": {"action": {"dtype": "float32"}}})
    )
    one_line_error(GfvlaError, lambda: score_dataset(tmp_path), "not a gfvla dataset", "gf.scene_graph")


def test_enrich_refuses_an_output_another_run_holds(tmp_path):
    from gfvla_conversion.run.enrich import enrich
    from gfvla_conversion.run.output_lock import OutputLock

    out = tmp_path / "enriched"
    with OutputLock(out):
        one_line_error(
            GfvlaError,
            lambda: enrich(tmp_path / "in", tmp_path / "tracks", out),
            "another conversion is writing it",
        )
