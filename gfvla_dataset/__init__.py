"""Read-only access to a LeRobot v3.0 dataset on disk: `meta/info.json` (features, path templates), the
`meta/episodes` table, the `data/*.parquet` files and where an episode's frames and video spans lie.

Plain files and pyarrow: no `LeRobotDataset`, so no torch. The converters, validation, scoring and the viewer
read datasets through this one place; writing stays with LeRobot (and `gfvla_conversion.write.dataset_meta`).
The one writer here, `video_writer.H264Writer`, makes the raw MP4s of recordings (demo folders, rollouts) for
both the converters' synthetic demos and the simulator, which may not import each other.
"""

from gfvla_dataset.files import DEFAULT_DATA_PATH, DatasetFiles
from gfvla_dataset.video_spans import EpisodeVideoSpan, spans_by_file, video_features, video_spans

__all__ = [
    "DEFAULT_DATA_PATH",
    "DatasetFiles",
    "EpisodeVideoSpan",
    "spans_by_file",
    "video_features",
    "video_spans",
]
