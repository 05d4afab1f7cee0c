"""The compiled per-frame image statistics give exactly LeRobot's numbers (every statistic, bit for bit, over
sequences of frames whose range grows and stays), fall back to LeRobot's code where NumPy sums in another
order, and are what LeRobot's streaming encoder threads use inside `lerobot_changes.installed()` (LeRobot's
own class again outside it)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gfvla_conversion import lerobot_changes
from gfvla_conversion.lerobot_changes import image_stats


def _frames(rng, n, shape, dtype, hi):
    """Frames whose value range grows now and then (the histogram is rebinned) and often stays."""
    out = []
    lo_v, hi_v = hi // 3, hi // 2
    for i in range(n):
        if i % 4 == 1:
            lo_v, hi_v = max(0, lo_v - rng.integers(0, hi // 8)), min(hi, hi_v + rng.integers(0, hi // 8))
        out.append(rng.integers(lo_v, hi_v + 1, shape).astype(dtype))
    return out


def _run(cls, frames):
    s = cls()
    for f in frames:
        s.update(f)
    return s


def _assert_same(a, b):
    sa, sb = a.get_statistics(), b.get_statistics()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert sa[k].dtype == sb[k].dtype, k
        np.testing.assert_array_equal(sa[k], sb[k], err_msg=k)
    for ha, hb in zip(a._histograms, b._histograms, strict=True):
        np.testing.assert_array_equal(ha, hb)
    for ea, eb in zip(a._bin_edges, b._bin_edges, strict=True):
        np.testing.assert_array_equal(ea, eb)


@pytest.mark.parametrize("dtype,hi", [(np.uint8, 255), (np.uint16, 65535), (np.uint16, 4095)])
@pytest.mark.parametrize("shape", [(120 * 160, 3), (19, 2), (7, 4), (5000, 3)])
def test_same_statistics_as_lerobot(dtype, hi, shape):
    rng = np.random.default_rng(hash((np.dtype(dtype).name, hi, shape)) % 2**32)
    frames = _frames(rng, 12, shape, dtype, hi)
    _assert_same(_run(image_stats.compiled_class(), frames), _run(image_stats.lerobot_class(), frames))


def test_same_statistics_on_a_constant_frame_and_on_real_image_statistics():
    rng = np.random.default_rng(3)
    flat = [np.full((600, 3), 117, np.uint8)] * 3  # min == max: all edges collapse onto one value in float32
    _assert_same(_run(image_stats.compiled_class(), flat), _run(image_stats.lerobot_class(), flat))
    # a smooth image with a few saturated pixels, downsampled the way LeRobot's encoder thread does it
    from lerobot.datasets.compute_stats import auto_downsample_height_width

    yy, xx = np.mgrid[0:480, 0:640]
    frames = []
    for t in range(6):
        img = np.stack([(xx + 7 * t) % 256, (yy + 3 * t) % 256, (xx + yy) // 5 % 256], -1).astype(np.uint8)
        img[rng.integers(0, 480, 50), rng.integers(0, 640, 50)] = 255
        chw = auto_downsample_height_width(img.transpose(2, 0, 1))
        frames.append(chw.transpose(1, 2, 0).reshape(-1, 3))
    _assert_same(_run(image_stats.compiled_class(), frames), _run(image_stats.lerobot_class(), frames))


def test_one_channel_and_float_frames_use_lerobots_code(monkeypatch):
    cls = image_stats.compiled_class()
    calls = []
    monkeypatch.setattr(image_stats, "_frame_moments", lambda *a: calls.append(a) or None)
    rng = np.random.default_rng(5)
    for frames in (
        [rng.integers(0, 4000, (300, 1)).astype(np.uint16) for _ in range(3)],
        [rng.random((300, 3)).astype(np.float32) for _ in range(3)],
        [np.asfortranarray(rng.integers(0, 256, (300, 3)).astype(np.uint8)) for _ in range(3)],
    ):
        _assert_same(_run(cls, frames), _run(image_stats.lerobot_class(), frames))
    assert not calls


def test_installed_where_lerobots_encoder_thread_looks_it_up(tmp_path, monkeypatch):
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets import compute_stats
    from lerobot.datasets.video_utils import StreamingVideoEncoder

    cls = image_stats.compiled_class()
    assert image_stats.compiled_class() is cls  # built once: LeRobot's class is not wrapped twice
    assert cls.__mro__[1] is image_stats.lerobot_class()
    used = []
    real_update = cls.update
    monkeypatch.setattr(
        cls, "update", lambda self, batch: used.append(batch.shape) or real_update(self, batch)
    )
    with lerobot_changes.installed(only=("image_stats",)):
        assert compute_stats.RunningQuantileStats is cls
        enc = StreamingVideoEncoder(fps=10, rgb_encoder=RGBEncoderConfig(vcodec="h264", preset="ultrafast"))
        enc.start_episode(["observation.images.cam"], tmp_path)
        rng = np.random.default_rng(0)
        for _ in range(4):
            enc.feed_frame("observation.images.cam", rng.integers(0, 256, (48, 64, 3), dtype=np.uint8))
        results = enc.finish_episode()
        enc.close()
    assert compute_stats.RunningQuantileStats is image_stats.lerobot_class()
    path, stats = results["observation.images.cam"]
    assert path.exists() and stats is not None
    assert used == [(48 * 64, 3)] * 4


def test_a_converted_dataset_has_the_statistics_lerobots_code_writes(tmp_path, monkeypatch):
    """`gfvla convert trials` of one bag twice, with the compiled statistics and with LeRobot's: the same
    stats.json, and the compiled class did the work of the first run."""
    from fixtures.cli import cli
    from fixtures.sources import TOPIC_MAP, make_bags

    bags = make_bags(tmp_path / "bags", n=1, duration=1.0)
    cls = image_stats.compiled_class()
    calls = []
    real_update = cls.update
    monkeypatch.setattr(cls, "update", lambda self, batch: calls.append(1) or real_update(self, batch))
    _, rc = cli(
        "convert", "trials", bags, "--out", tmp_path / "compiled", "--map", TOPIC_MAP, "--no-progress"
    )
    assert rc == 0 and calls
    monkeypatch.setattr(image_stats, "replace", lambda: None)  # the run keeps LeRobot's own class
    first_run = len(calls)
    _, rc = cli("convert", "trials", bags, "--out", tmp_path / "lerobot", "--map", TOPIC_MAP, "--no-progress")
    assert rc == 0 and len(calls) == first_run
    compiled = json.loads((tmp_path / "compiled" / "meta" / "stats.json").read_text())
    lerobot = json.loads((tmp_path / "lerobot" / "meta" / "stats.json").read_text())
    image_keys = [k for k in lerobot if k.startswith("observation.images.")]
    assert image_keys
    assert compiled == lerobot
