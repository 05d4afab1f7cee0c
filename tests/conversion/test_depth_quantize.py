"""LeRobot's depth quantization looked up in a table LeRobot's own function fills (`depth_quantize`): the same
12-bit codes and video frames as `quantize_depth` for every uint16 value, at any frame shape and parameter
set; everything else goes to LeRobot's function; a converted dataset's depth video decodes to the same codes."""

from __future__ import annotations

import numpy as np
import pytest

from fixtures.datasets import CONFIG, analyze, depth_video_frames, make_episode, spec
from gfvla_conversion.lerobot_changes import depth_quantize

pytestmark = pytest.mark.timeout(240)


def every_value_shuffled(shape, seed=0) -> np.ndarray:
    """A uint16 frame of `shape` (at least 65,536 pixels) holding every uint16 value, the rest random, shuffled."""
    rng = np.random.default_rng(seed)
    n = int(np.prod(shape))
    values = np.concatenate(
        [
            np.arange(1 << 16, dtype=np.uint16),
            rng.integers(0, 1 << 16, max(0, n - (1 << 16)), dtype=np.uint16),
        ]
    )
    rng.shuffle(values)
    return values.reshape(shape)


@pytest.mark.parametrize("shape", [(480, 640), (479, 641), (256, 256, 1)])
@pytest.mark.parametrize(
    "params",
    [
        {},
        {"use_log": False},
        {"depth_min": 0.2, "depth_max": 3.0, "shift": 0.5},
        {"depth_min": 0.0, "depth_max": 10.0, "use_log": False},
    ],
    ids=["defaults", "linear", "log-range", "linear-range"],
)
def test_same_codes_and_frames_as_lerobots_quantize_depth(shape, params):
    lerobot = depth_quantize.lerobot_quantize_depth()
    d = every_value_shuffled(shape)
    codes = depth_quantize.quantize_depth_by_table(d, video_backend=None, **params)
    assert codes.dtype == np.uint16
    assert np.array_equal(codes, lerobot(d, video_backend=None, **params))
    ours, theirs = depth_quantize.quantize_depth_by_table(d, **params), lerobot(d, **params)
    assert ours.format.name == theirs.format.name and (ours.width, ours.height) == (
        theirs.width,
        theirs.height,
    )
    assert np.array_equal(ours.to_ndarray(), theirs.to_ndarray())


def test_other_inputs_go_to_lerobots_function(monkeypatch):
    calls = []
    own = depth_quantize.lerobot_quantize_depth()
    monkeypatch.setattr(
        depth_quantize, "_lerobot", lambda *a, **k: calls.append(k.get("input_unit")) or own(*a, **k)
    )
    metres = np.random.default_rng(1).uniform(0.2, 3.0, (48, 64)).astype(np.float32)
    assert np.array_equal(
        depth_quantize.quantize_depth_by_table(metres, video_backend=None), own(metres, video_backend=None)
    )
    depth_quantize.quantize_depth_by_table(
        every_value_shuffled((256, 256)), video_backend=None, input_unit="mm"
    )
    assert calls == ["auto", "mm"]  # float metres and an explicit unit: LeRobot's own code


def test_a_converted_depth_video_holds_the_same_codes(tmp_path):
    from lerobot.datasets import video_utils

    from gfvla_conversion import lerobot_changes
    from gfvla_conversion.write.writer import EnrichedDatasetWriter

    videos = {}
    for name in (
        "table",
        "lerobot",
    ):  # inside the conversion's switch, and outside it: LeRobot's own function
        with lerobot_changes.installed(only=("depth_quantize",) if name == "table" else ()):
            with EnrichedDatasetWriter(tmp_path / name, spec(depth=True), engine_config=CONFIG) as w:
                is_table = video_utils.quantize_depth is depth_quantize.quantize_depth_by_table
                assert is_table == (name == "table")
                ep = make_episode(0, depth=True)
                w.add_episode(ep, analyze(ep.tracks))
        videos[name] = depth_video_frames(tmp_path / name)[1]
    assert video_utils.quantize_depth is depth_quantize.lerobot_quantize_depth()
    assert len(videos["table"]) == len(videos["lerobot"]) == make_episode(0).num_frames
    assert all(np.array_equal(a, b) for a, b in zip(videos["table"], videos["lerobot"]))
