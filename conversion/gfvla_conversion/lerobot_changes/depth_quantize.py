"""LeRobot's depth quantization for 16-bit frames, looked up in a table that LeRobot's own function fills.

Before a depth frame reaches the lossless 12-bit encoder, LeRobot's encoder thread maps every pixel through
`lerobot.datasets.depth_utils.quantize_depth`: a float32 copy of the frame, a logarithm, a rescale, a rounding
and a clip, about 5 ms per 640x480 frame on a 2-core machine while perception and the other encoders run, paid
for every frame of every depth camera. The mapping is elementwise: each pixel's 12-bit code depends only on
its own value and on the encoder's parameters. So for integer (uint16, millimetre) frames,
`quantize_depth_by_table` computes the codes of all 65,536 possible values once per parameter set, by calling
LeRobot's `quantize_depth` on an array that holds each value once, and afterwards looks every pixel up in that
table: the same codes by construction, in a fraction of the time. Anything else (float depth in metres,
tensors, an explicit unit) goes to LeRobot's function.

`replace()` puts it where LeRobot's video encoders look it up (`lerobot.datasets.video_utils`) and `restore()`
puts LeRobot's back (called only by this room's `install()` / `uninstall()`); `lerobot_quantize_depth()` is
LeRobot's own function.
"""

from __future__ import annotations

import sys
import threading
from typing import Any

import numpy as np

_lerobot: Any = None  # LeRobot's quantize_depth, kept when it is first replaced
_tables: dict[tuple, np.ndarray] = {}
_tables_lock = threading.Lock()


def lerobot_quantize_depth() -> Any:
    """LeRobot's own `quantize_depth`, installed or not."""
    if _lerobot is not None:
        return _lerobot
    from lerobot.datasets import depth_utils

    return depth_utils.quantize_depth


def code_table(depth_min: float, depth_max: float, shift: float, use_log: bool) -> np.ndarray:
    """The 12-bit code LeRobot's `quantize_depth` gives each uint16 depth value (65,536 entries), made once
    per parameter set by LeRobot's function itself."""
    key = (float(depth_min), float(depth_max), float(shift), bool(use_log))
    table = _tables.get(key)
    if table is None:
        with _tables_lock:
            table = _tables.get(key)
            if table is None:
                every_value = np.arange(1 << 16, dtype=np.uint16).reshape(256, 256)
                table = np.asarray(
                    lerobot_quantize_depth()(
                        every_value,
                        depth_min=depth_min,
                        depth_max=depth_max,
                        shift=shift,
                        use_log=use_log,
                        video_backend=None,
                    ),
                    dtype=np.uint16,
                ).reshape(-1)
                table.flags.writeable = False
                _tables[key] = table
    return table


def quantize_depth_by_table(
    depth: Any,
    depth_min: float | None = None,
    depth_max: float | None = None,
    shift: float | None = None,
    use_log: bool | None = None,
    pix_fmt: str | None = None,
    video_backend: str | None = "pyav",
    input_unit: str = "auto",
) -> Any:
    """`quantize_depth` with LeRobot's signature and results; uint16 frames through `code_table`."""
    from lerobot.datasets import depth_utils as du

    depth_min = du.DEFAULT_DEPTH_MIN if depth_min is None else depth_min
    depth_max = du.DEFAULT_DEPTH_MAX if depth_max is None else depth_max
    shift = du.DEFAULT_DEPTH_SHIFT if shift is None else shift
    use_log = du.DEFAULT_DEPTH_USE_LOG if use_log is None else use_log
    pix_fmt = du.DEFAULT_DEPTH_PIX_FMT if pix_fmt is None else pix_fmt
    if not (
        isinstance(depth, np.ndarray)
        and depth.dtype == np.uint16
        and input_unit == "auto"
        and video_backend in ("pyav", None)
    ):
        return lerobot_quantize_depth()(
            depth,
            depth_min=depth_min,
            depth_max=depth_max,
            shift=shift,
            use_log=use_log,
            pix_fmt=pix_fmt,
            video_backend=video_backend,
            input_unit=input_unit,
        )
    d = du.squeeze_single_channel(depth)
    table = code_table(depth_min, depth_max, shift, use_log)
    quantized = np.take(table, d)
    if video_backend != "pyav":
        return quantized
    import av

    # as LeRobot's quantize_depth builds the frame from its codes
    frame = av.VideoFrame.from_ndarray(quantized, format=pix_fmt)
    du.write_u16_plane(frame.planes[0], quantized)
    return frame


def replace() -> None:
    """Make LeRobot's video encoders quantize uint16 depth frames through `code_table`."""
    global _lerobot
    from lerobot.datasets import depth_utils, video_utils

    if _lerobot is None:
        _lerobot = depth_utils.quantize_depth
    video_utils.quantize_depth = quantize_depth_by_table


def restore() -> None:
    """LeRobot's own `quantize_depth` where its video encoders look it up."""
    from lerobot.datasets import video_utils

    video_utils.quantize_depth = lerobot_quantize_depth()


def replaced() -> bool:
    """Whether LeRobot looks this part up here now (never imports LeRobot)."""
    video_utils = sys.modules.get("lerobot.datasets.video_utils")  # not imported: nothing replaced
    return video_utils is not None and video_utils.quantize_depth is quantize_depth_by_table
