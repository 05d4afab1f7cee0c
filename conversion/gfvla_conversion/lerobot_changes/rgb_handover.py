"""RGB frames handed from LeRobot's streaming encoder threads to PyAV without a round trip through PIL.

For every RGB frame, LeRobot's encoder thread runs `av.VideoFrame.from_image(Image.fromarray(frame))`: PIL
unpacks the array's 3-byte pixels into its own 4-byte layout and `from_image` asks it to pack them back
(`tobytes()`) before copying them into the frame: about 1.1 ms per 640x480 frame with the interpreter lock
held, against 0.23 ms for the copy alone (about 1 s of a two-camera demo conversion's 35 s of CPU).

`from_image` reads three things of the image: `mode`, `size` and `tobytes()`. `replace()` puts a stand-in for
PIL's `Image` module into `lerobot.datasets.video_utils` whose `fromarray` gives, for an (H, W, 3) uint8
array, an `RGBArrayImage` that answers those three from the array itself: `tobytes()` is the array's C-order
bytes, which is what PIL's RGB image packs to, so the encoder receives the same pixels byte for byte
(`tests/conversion/test_rgb_handover.py`). Every other array, and every other name of the module (`open` for
LeRobot's batch encoding from PNG files), is PIL's own. `restore()` puts PIL's module back; both are called
only by this room's `install()` / `uninstall()`.
"""

from __future__ import annotations

import sys
import types
from typing import Any

import numpy as np


class RGBArrayImage:
    """What `av.VideoFrame.from_image` reads of an RGB `PIL.Image`, backed by an (H, W, 3) uint8 array."""

    __slots__ = ("array",)
    mode = "RGB"

    def __init__(self, array: np.ndarray) -> None:
        self.array = array

    @property
    def size(self) -> tuple[int, int]:
        return self.array.shape[1], self.array.shape[0]

    def tobytes(self) -> bytes:
        return self.array.tobytes()


class _ImageModule(types.ModuleType):
    """PIL's `Image` module with `fromarray` answering RGB uint8 arrays with an `RGBArrayImage`."""

    def __init__(self, pil_image: types.ModuleType) -> None:
        super().__init__(pil_image.__name__, pil_image.__doc__)
        self._pil = pil_image

    def fromarray(self, obj: Any, *args: Any, **kwargs: Any) -> Any:
        if (
            not args
            and not kwargs
            and isinstance(obj, np.ndarray)
            and obj.dtype == np.uint8
            and obj.ndim == 3
            and obj.shape[2] == 3
        ):
            return RGBArrayImage(obj)
        return self._pil.fromarray(obj, *args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pil, name)


def replace() -> None:
    """Make LeRobot's streaming encoder threads hand RGB frames to PyAV as `RGBArrayImage`s."""
    from lerobot.datasets import video_utils

    if not isinstance(video_utils.Image, _ImageModule):
        video_utils.Image = _ImageModule(video_utils.Image)


def restore() -> None:
    """PIL's own `Image` module in LeRobot's video module."""
    from lerobot.datasets import video_utils

    video_utils.Image = lerobot_image_module()


def replaced() -> bool:
    """Whether LeRobot looks this part up here now (never imports LeRobot)."""
    video_utils = sys.modules.get("lerobot.datasets.video_utils")  # not imported: nothing replaced
    return video_utils is not None and isinstance(video_utils.Image, _ImageModule)


def lerobot_image_module() -> types.ModuleType:
    """PIL's `Image` module as LeRobot's video module imported it, installed or not."""
    from lerobot.datasets import video_utils

    image = video_utils.Image
    return image._pil if isinstance(image, _ImageModule) else image
