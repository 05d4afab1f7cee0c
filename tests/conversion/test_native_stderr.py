"""LiteRT's console chatter kept off the console (`native_stderr`): while a call runs, fd 2 is captured;
afterwards everything that is not that chatter reaches the real stderr, in order, even when the call raises;
one filter serves many captures; the mediapipe back-end prints none of it, whichever inference it comes on."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest
from conftest import shared_dir

from gfvla_conversion.common.native_stderr import NativeStderrFilter, is_litert_chatter

SEEN_ON_A_REAL_VIDEO = [  # what MediaPipe 0.10 / LiteRT printed converting shared/fixtures/real/human_hand_video.mp4
    "INFO: [environment.cc:36] Creating LiteRT environment with options\n",
    "INFO: [accelerator_registry.cc:54] RegisterAccelerator: ptr=0x7f5fa4032770, name=CpuAccelerator\n",
    "INFO: Created TensorFlow Lite XNNPACK delegate for CPU.\n",
    "WARNING: Read-only tensor #3 (model_1/model/up_sampling2d_1/mul) has an unaligned buffer "
    "(0x7f5fb482a1c2, "
    "required alignment 4); copying to an aligned heap buffer.\n",
    "WARNING: Logging before InitGoogle() is written to STDERR\n",
    "W0000 00:00:1797926301.572728   18696 inference_runner_litert.cc:1433] Input tensor memory is not "
    "aligned\n",
    "I0000 00:00:1797926301.596697   18695 gl_context.cc:369] GL version: 3.2\n",
]


def test_the_chatter_is_recognised_and_errors_are_not():
    assert all(is_litert_chatter(line) for line in SEEN_ON_A_REAL_VIDEO)
    for line in (
        "E0000 00:00:1797926301.572728   18696 graph.cc:12] Calculator failed\n",
        "gfvla convert: error: x\n",
        "warning: /d: left_hand found on 0 % of frames\n",
        "[libx264 @ 0x55] frame I:153\n",
        "WARNING: something else\n",
    ):
        assert not is_litert_chatter(line), line


def test_everything_else_written_meanwhile_reaches_stderr_in_order(capfd):
    with NativeStderrFilter() as quiet, quiet.capturing():
        os.write(2, "".join(SEEN_ON_A_REAL_VIDEO[:3]).encode())
        print("from python", file=sys.stderr)
        os.write(2, b"E0000 00:00:1.5   1 graph.cc:12] real error\n" + SEEN_ON_A_REAL_VIDEO[5].encode())
        os.write(2, b"progress 50%\rprogress 100%\n")
    print("after", file=sys.stderr)
    assert capfd.readouterr().err == (
        "from python\nE0000 00:00:1.5   1 graph.cc:12] real error\nprogress 50%\rprogress 100%\nafter\n"
    )


def test_a_call_that_raises_gives_stderr_back_with_what_it_wrote(capfd):
    with pytest.raises(RuntimeError, match="boom"):
        with NativeStderrFilter() as quiet, quiet.capturing():
            os.write(2, SEEN_ON_A_REAL_VIDEO[0].encode() + b"last words\n")
            raise RuntimeError("boom")
    os.write(2, b"then\n")
    assert capfd.readouterr().err == "last words\nthen\n"


def test_one_filter_serves_many_captures_each_passing_on_its_own_lines_once(capfd):
    with NativeStderrFilter() as quiet:
        for i in range(3):
            with quiet.capturing():
                os.write(2, SEEN_ON_A_REAL_VIDEO[5].encode() + f"call {i}\n".encode())
            os.write(2, f"between {i}\n".encode())
    assert capfd.readouterr().err == "call 0\nbetween 0\ncall 1\nbetween 1\ncall 2\nbetween 2\n"
    with pytest.raises(RuntimeError, match="outside its with-block"):
        with quiet.capturing():
            pass


REAL_VIDEO = shared_dir() / "fixtures" / "real" / "human_hand_video.mp4"


def test_the_mediapipe_back_end_prints_no_litert_chatter():
    from gfvla_conversion.perception.mediapipe_hands import default_bundle

    if not default_bundle().is_file() or not REAL_VIDEO.exists():
        pytest.skip("needs the hand landmarker bundle (set-up assembles it) and shared/fixtures/real")
    code = textwrap.dedent("""
        import sys
        from pathlib import Path
        from gfvla_conversion.readers.demo_frames import VideoFrames
        from gfvla_conversion.perception import PerceptionInput, create_backend
        video = VideoFrames.open(Path(sys.argv[1]))
        video.expected = 10
        be = create_backend("mediapipe", {"mediapipe": {"default_fov_deg": 60}})
        det = be.detect(PerceptionInput(Path(sys.argv[1]), 30.0, 10, {"cam": video}))
        print("hand seen on", int(det.tracks.valid.any(axis=1).sum()), "frames", file=sys.stderr)
    """)
    r = subprocess.run(
        [sys.executable, "-c", code, str(REAL_VIDEO)], capture_output=True, text=True, timeout=240
    )
    assert r.returncode == 0, r.stderr[-2000:]
    lines = [line for line in r.stderr.splitlines() if "torchcodec" not in line]  # LeRobot's import, not ours
    assert [line for line in lines if line.startswith(("INFO:", "W0000", "I0000", "WARNING:"))] == [], (
        r.stderr
    )
    assert any(line.startswith("hand seen on") for line in lines)


def test_the_mediapipe_back_end_filters_every_inference_not_only_the_first():
    """LiteRT prints its unaligned-input warning on whichever inference first meets an unaligned buffer (on
    the CI machine a later one); a stand-in inference prints chatter and a line of its own on the sixth frame."""
    from gfvla_conversion.perception.mediapipe_hands import default_bundle

    if not default_bundle().is_file() or not REAL_VIDEO.exists():
        pytest.skip("needs the hand landmarker bundle (set-up assembles it) and shared/fixtures/real")
    code = textwrap.dedent("""
        import os, sys
        from pathlib import Path
        from mediapipe.tasks.python import vision
        from gfvla_conversion.readers.demo_frames import VideoFrames
        from gfvla_conversion.perception import PerceptionInput, create_backend
        real_detect = vision.HandLandmarker.detect_for_video
        def detect(self, image, timestamp_ms):
            if timestamp_ms == 167:
                os.write(2, sys.argv[2].encode() + b"\\nsixth frame\\n")
            return real_detect(self, image, timestamp_ms)
        vision.HandLandmarker.detect_for_video = detect
        video = VideoFrames.open(Path(sys.argv[1]))
        video.expected = 8
        be = create_backend("mediapipe", {"mediapipe": {"default_fov_deg": 60}})
        be.detect(PerceptionInput(Path(sys.argv[1]), 30.0, 8, {"cam": video}))
    """)
    chatter = SEEN_ON_A_REAL_VIDEO[5].strip()
    r = subprocess.run(
        [sys.executable, "-c", code, str(REAL_VIDEO), chatter], capture_output=True, text=True, timeout=240
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "sixth frame" in r.stderr.splitlines()
    assert "Input tensor memory is not aligned" not in r.stderr, r.stderr
