"""The depth videos' x265 settings: coding units of at most 16 px and mode decision at rate-distortion level 1
by default (`EncodingOptions.depth_ctu`, `depth_rd`), the preset's own on request; LeRobot's keyframe interval
by default, another on request (`depth_gop`); bad values refused in one line; the video stays lossless (it
decodes to exactly the 12-bit codes LeRobot's quantization gives each frame) and has its keyframes where asked."""

from __future__ import annotations

import numpy as np
import pytest

from fixtures.datasets import CONFIG, analyze, depth_video_frames, make_episode, spec
from gfvla_conversion.write.encoding import EncodingOptions, depth_encoder
from gfvla_data.errors import GfvlaError

pytestmark = pytest.mark.timeout(240)


def x265_params(enc) -> dict[str, str]:
    return dict(kv.split("=", 1) for kv in enc.extra_options["x265-params"].split(":"))


def test_coding_units_of_16_px_by_default_and_the_presets_on_request():
    assert EncodingOptions().depth_ctu == 16
    assert x265_params(depth_encoder())["ctu"] == "16"
    assert x265_params(depth_encoder("medium", 64))["ctu"] == "64"
    params = x265_params(depth_encoder("medium", None))
    assert "ctu" not in params and params["lossless"] == "1"


def test_rate_distortion_level_1_by_default_and_the_presets_on_request():
    assert EncodingOptions().depth_rd == 1
    assert x265_params(depth_encoder())["rd"] == "1"
    assert x265_params(depth_encoder("medium", None, rd=4))["rd"] == "4"
    assert "rd" not in x265_params(depth_encoder("medium", None, rd=None))


def test_the_command_line_passes_the_choice_and_refuses_others():
    from gfvla_cli.main import build_parser
    from gfvla_conversion.commands import options_from_args

    def encoding(*extra):
        return options_from_args(
            build_parser().parse_args(["convert", "demos", "d", "--out", "o", *extra])
        ).encoding

    assert encoding().depth_ctu == 16
    assert encoding("--depth-ctu", "32").depth_ctu == 32
    assert encoding("--depth-ctu", "preset").depth_ctu is None
    assert encoding().depth_rd == 1 and encoding("--depth-rd", "3").depth_rd == 3
    assert encoding("--depth-rd", "preset").depth_rd is None
    assert encoding().depth_gop is None and encoding("--depth-gop", "10").depth_gop == 10
    for bad in (["--depth-ctu", "8"], ["--depth-rd", "0"], ["--depth-gop", "ten"]):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["convert", "demos", "d", "--out", "o", *bad])
    with pytest.raises(GfvlaError, match="--depth-ctu 8: use one of 16, 32, 64 or preset"):
        EncodingOptions(depth_ctu=8)
    with pytest.raises(GfvlaError, match="--depth-rd 7: use one of 1, 2, 3, 4, 5, 6 or preset"):
        EncodingOptions(depth_rd=7)
    for gop in (0, -2):
        with pytest.raises(GfvlaError, match=f"--depth-gop {gop}: use a whole number of frames >= 1"):
            encoding("--depth-gop", str(gop))


def test_lerobots_keyframe_interval_by_default_and_another_on_request():
    from lerobot.configs.video import DepthEncoderConfig

    assert depth_encoder().g == DepthEncoderConfig().g == 2
    assert depth_encoder(gop=10).g == 10


def test_options_of_an_earlier_run_spec_get_the_defaults():
    old = {"streaming": True, "depth_preset": "ultrafast", "queue_frames": 30}  # written before depth_ctu
    assert EncodingOptions.from_dict(old).depth_ctu == 16
    assert EncodingOptions.from_dict(old).depth_gop is None
    assert EncodingOptions.from_dict(old).depth_rd == 1
    assert EncodingOptions.from_dict(EncodingOptions(depth_rd=None).to_dict()).depth_rd is None
    assert EncodingOptions.from_dict(EncodingOptions(depth_gop=7).to_dict()).depth_gop == 7
    assert EncodingOptions.from_dict(EncodingOptions(depth_ctu=None).to_dict()).depth_ctu is None


@pytest.mark.parametrize(
    ("ctu", "rd", "gop"), [(16, 1, None), (None, None, 5)], ids=["ctu16-rd1", "preset-gop5"]
)
def test_the_depth_video_is_lossless_and_encoded_as_asked(tmp_path, ctu, rd, gop):
    import av

    from gfvla_conversion.lerobot_changes import depth_quantize
    from gfvla_conversion.write.writer import EnrichedDatasetWriter

    ep = make_episode(0, depth=True)
    with EnrichedDatasetWriter(
        tmp_path / "ds",
        spec(depth=True),
        engine_config=CONFIG,
        encoding=EncodingOptions(depth_ctu=ctu, depth_rd=rd, depth_gop=gop),
    ) as w:
        w.add_episode(ep, analyze(ep.tracks))
    video, decoded = depth_video_frames(tmp_path / "ds")
    quantize = depth_quantize.lerobot_quantize_depth()
    expected = [quantize(d, video_backend=None) for d in ep.depth["top"]]
    assert len(decoded) == len(expected) == ep.num_frames
    assert all(np.array_equal(a, b) for a, b in zip(decoded, expected))
    # x265 writes the options it encoded with into the stream (an SEI message)
    options = video.read_bytes().split(b"options: ", 1)[1].split(b"\x00", 1)[0].split()
    assert (b"ctu=16" in options) == (ctu == 16)
    assert b"ctu=32" in options or ctu == 16  # ultrafast's own
    assert (b"rd=1" in options) == (rd == 1)
    assert b"rd=2" in options or rd == 1  # ultrafast's own
    with av.open(str(video)) as c:  # in display order
        keyframes = [i for i, frame in enumerate(c.decode(c.streams.video[0])) if frame.key_frame]
    assert keyframes == list(range(0, ep.num_frames, gop or 2))
