"""Perception back-ends for human demonstrations, chosen by name.

| name        | gives                                                     | needs                                   |
|-------------|-----------------------------------------------------------|-----------------------------------------|
| `aruco`     | 6D poses of every entity in markers.yaml                  | markers.yaml, calibration (depth helps) |
| `mediapipe` | left/right hand 6D pose + openness                        | scripts/setup_mediapipe.sh; calibration |
| `sam2`      | object positions (mask centroids in 3D)                   | a local SAM2 checkpoint, depth, prompts |
| `tracks`    | anything: imported tracks of another tracker              | a tracks .parquet/.csv                  |
| `rgbd_blocks` | coloured blocks' 6D poses (yaw observed), no markers    | objects.yaml, depth, calibration        |

Names join with `+` (e.g. `mediapipe+aruco`: hands from MediaPipe, objects from markers); an entity found by
two back-ends keeps the first one's track. Options go to each back-end's constructor by name:
`create_backend("mediapipe+aruco", {"mediapipe": {"camera": "top"}})`.
"""

from __future__ import annotations

from importlib import import_module
from pathlib import Path

from gfvla_conversion.perception.base import Backend, Detections, PerceptionInput, merge_detections
from gfvla_data.errors import GfvlaError
from gfvla_data.tracks import Entity

# name -> "module:class", imported only when used (MediaPipe and torch are heavy and optional).
BACKENDS: dict[str, str] = {
    "aruco": "gfvla_conversion.perception.aruco:ArucoBackend",
    "mediapipe": "gfvla_conversion.perception.mediapipe_hands:MediaPipeHandsBackend",
    "sam2": "gfvla_conversion.perception.sam2_masks:Sam2Backend",
    "tracks": "gfvla_conversion.perception.imported:ImportedTracksBackend",
    "rgbd_blocks": "gfvla_conversion.perception.rgbd_blocks:RgbdBlocksBackend",
}


def create_backend(spec: str, options: dict[str, dict] | None = None) -> Backend:
    """A back-end by name (or `a+b` for several); `options[name]` are passed to that back-end's constructor."""
    options = options or {}
    names = [n.strip() for n in spec.split("+") if n.strip()]
    unknown = [n for n in names if n not in BACKENDS] + [n for n in options if n not in names]
    if not names or unknown:
        raise GfvlaError(
            f"unknown perception back-end {unknown[0] if unknown else spec!r}; "
            f"choose from {sorted(BACKENDS)} (join several with '+')"
        )
    parts = []
    for n in names:
        module, cls = BACKENDS[n].split(":")
        try:
            parts.append(getattr(import_module(module), cls)(**options.get(n, {})))
        except TypeError as exc:
            raise GfvlaError(f"perception back-end {n!r}: bad option ({exc}); see its docstring") from None
    return parts[0] if len(parts) == 1 else CombinedBackend(parts)


class CombinedBackend:
    def __init__(self, parts: list[Backend]) -> None:
        self.parts = parts
        self.name = "+".join(p.name for p in parts)

    def entities(self, source: Path) -> list[Entity] | None:
        """Every part's entities in part order (duplicates are dropped by the roster union); None when a part
        can only tell by detecting."""
        parts = [p.entities(source) for p in self.parts]
        return None if any(e is None for e in parts) else [e for ents in parts for e in ents]

    def detect(self, inp: PerceptionInput) -> Detections:
        return merge_detections([p.detect(inp) for p in self.parts], str(inp.source))


__all__ = ["BACKENDS", "Backend", "Detections", "PerceptionInput", "create_backend"]
