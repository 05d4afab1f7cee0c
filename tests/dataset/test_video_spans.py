"""`video_spans`: each meta/episodes row's span in its video feature's MP4, the file named by info.json's template."""

from __future__ import annotations

import numpy as np

from gfvla_dataset import EpisodeVideoSpan, spans_by_file, video_features, video_spans

KEY = "observation.images.top"
INFO = {"video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"}


def _episodes() -> dict:
    return {
        "episode_index": np.array([0, 1, 2]),
        "length": np.array([10, 12, 8]),
        f"videos/{KEY}/chunk_index": np.array([0, 0, 1]),
        f"videos/{KEY}/file_index": np.array([0, 0, 3]),
        f"videos/{KEY}/from_timestamp": np.array([0.0, 1.0, 0.0]),
        f"videos/{KEY}/to_timestamp": np.array([1.0, 2.2, 0.8]),
    }


def test_spans_in_row_order_with_their_files():
    spans = video_spans(INFO, _episodes(), KEY)
    first = f"videos/{KEY}/chunk-000/file-000.mp4"
    assert spans == [
        EpisodeVideoSpan(first, 0, 0.0, 1.0, 10),
        EpisodeVideoSpan(first, 1, 1.0, 2.2, 12),
        EpisodeVideoSpan(f"videos/{KEY}/chunk-001/file-003.mp4", 2, 0.0, 0.8, 8),
    ]
    grouped = spans_by_file(spans)
    assert list(grouped) == [first, f"videos/{KEY}/chunk-001/file-003.mp4"]
    assert [sp.episode for sp in grouped[first]] == [0, 1]


def test_a_missing_span_column_gives_none():
    eps = _episodes()
    del eps[f"videos/{KEY}/to_timestamp"]
    assert video_spans(INFO, eps, KEY) is None
    assert video_spans(INFO, _episodes(), "observation.images.side") is None


def test_video_features_in_info_order():
    info = {"features": {"b": {"dtype": "video"}, "state": {"dtype": "float32"}, "a": {"dtype": "video"}}}
    assert list(video_features(info)) == ["b", "a"]
