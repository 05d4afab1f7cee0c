"""RGB frames reach PyAV from LeRobot's encoder threads without PIL (`rgb_handover`): the same frame bytes as
`VideoFrame.from_image(PIL.Image.fromarray(a))` for every RGB uint8 array (views and odd sizes included),
PIL's own image for every other array and PIL's own module for every other name; a converted dataset's RGB
video holds the same frames as with LeRobot's own hand-over."""

from __future__ import annotations

import av
import numpy as np
import pytest
from PIL import Image

from fixtures.datasets import CONFIG, analyze, make_episode, spec
from gfvla_conversion.lerobot_changes import rgb_handover

pytestmark = pytest.mark.timeout(240)

RNG = np.random.default_rng(0)


def arrays():
    yield "640x480", RNG.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    yield "odd size", RNG.integers(0, 256, (479, 641, 3), dtype=np.uint8)
    chw = RNG.integers(0, 256, (3, 120, 160), dtype=np.uint8)
    yield "transposed view", chw.transpose(1, 2, 0)
    yield "every other column", RNG.integers(0, 256, (48, 128, 3), dtype=np.uint8)[:, ::2]


@pytest.mark.parametrize(("name", "array"), list(arrays()), ids=[n for n, _ in arrays()])
def test_the_same_frame_as_through_pil(name, array):
    module = rgb_handover._ImageModule(Image)
    ours = module.fromarray(array)
    assert isinstance(ours, rgb_handover.RGBArrayImage)
    a, b = av.VideoFrame.from_image(ours), av.VideoFrame.from_image(Image.fromarray(array))
    assert (
        (a.width, a.height, a.format.name)
        == (b.width, b.height, b.format.name)
        == (array.shape[1], array.shape[0], "rgb24")
    )
    assert np.array_equal(
        a.to_ndarray(), b.to_ndarray()
    )  # the pixels (a plane's row padding is not initialized)
    assert np.array_equal(a.to_ndarray(), array)


def test_other_arrays_and_names_are_pils():
    module = rgb_handover._ImageModule(Image)
    for other in (
        np.zeros((8, 8), np.uint8),
        np.zeros((8, 8, 4), np.uint8),
        np.zeros((8, 8, 1), np.uint8)[..., 0],
    ):
        assert isinstance(module.fromarray(other), Image.Image)
    assert isinstance(
        module.fromarray(np.zeros((8, 8, 3), np.uint8), mode="RGB"), Image.Image
    )  # PIL's arguments
    with pytest.raises(TypeError):  # as PIL refuses it
        module.fromarray(np.zeros((8, 8, 3), np.float64))
    assert module.open is Image.open and module.Image is Image.Image


def test_a_converted_rgb_video_holds_the_same_frames(tmp_path):
    from lerobot.datasets import video_utils

    from gfvla_conversion import lerobot_changes
    from gfvla_conversion.write.writer import EnrichedDatasetWriter

    frames = {}
    for name in ("handover", "lerobot"):  # inside the conversion's switch, and outside it: PIL itself
        with lerobot_changes.installed(only=("rgb_handover",) if name == "handover" else ()):
            with EnrichedDatasetWriter(tmp_path / name, spec(), engine_config=CONFIG) as w:
                assert isinstance(video_utils.Image, rgb_handover._ImageModule) == (name == "handover")
                ep = make_episode(0)
                w.add_episode(ep, analyze(ep.tracks))
        (video,) = (tmp_path / name / "videos").rglob("*.mp4")
        with av.open(str(video)) as c:
            frames[name] = [f.to_ndarray(format="rgb24") for f in c.decode(c.streams.video[0])]
    assert video_utils.Image is rgb_handover.lerobot_image_module()
    assert len(frames["handover"]) == len(frames["lerobot"]) == make_episode(0).num_frames
    assert all(np.array_equal(a, b) for a, b in zip(frames["handover"], frames["lerobot"]))
