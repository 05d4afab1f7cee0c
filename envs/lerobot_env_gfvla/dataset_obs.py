"""What a training dataset says the env must observe: `--env.dataset_root=DATA` reads it from `meta/info.json`.

A policy consumes exactly the dataset's observation features, so the env follows the dataset: its cameras and
their size (`observation.images.<cam>`), `observation.environment_state` (block poses in the dataset's object
order) and `observation.scene_graph` (the dataset's entity roster and engine settings, from the first
episode's `gf.provenance`). Anything the env cannot provide is a one-line error naming the dataset's feature
and the env's side.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from gfvla_data.errors import GfvlaError

IMAGES = "observation.images."
STATE = "observation.state"
ENV_STATE = "observation.environment_state"
SCENE_GRAPH = "observation.scene_graph"
ACTION = "action"
ARM_DIMS = 14
POSE_FIELDS = 6


@dataclass(frozen=True)
class DatasetObservation:
    root: Path
    fps: int
    cameras: dict[str, tuple[int, int]]  # name -> (height, width)
    env_state_objects: tuple[str, ...] | None  # None: the dataset has no observation.environment_state
    scene_graph: dict | None = None  # {"hands", "objects", "max_entities", "engine"}; None: no scene graph
    unknown: tuple[str, ...] = field(default_factory=tuple)  # observation features the env has no source for


def _features(root: Path) -> tuple[dict, int]:
    info = root / "meta" / "info.json"
    if not info.is_file():
        raise GfvlaError(
            f"--env.dataset_root={root}: no meta/info.json; pass the root of the LeRobot dataset the "
            "policy was trained on"
        )
    try:
        doc = json.loads(info.read_text())
        return dict(doc["features"]), int(doc["fps"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise GfvlaError(
            f"{info}: cannot be read as a LeRobot info.json ({type(exc).__name__}: {exc}); pass a "
            "LeRobot v3 dataset root"
        ) from None


def _provenance(root: Path) -> dict:
    import pyarrow.parquet as pq

    files = sorted((root / "data").rglob("*.parquet"))
    if not files:
        raise GfvlaError(f"{root}: no data/*.parquet; the dataset has no frames")
    if "gf.provenance" not in pq.read_schema(files[0]).names:
        raise GfvlaError(
            f"{root}: has observation.scene_graph but no gf.provenance column, so its entity roster is "
            "unknown; evaluate with a dataset converted by gfvla"
        )
    first = pq.ParquetFile(files[0]).read_row_group(0, columns=["gf.provenance"]).column(0)[0].as_py()
    return json.loads(first)


def _vector_names(features: dict, key: str) -> list[str]:
    names = features[key].get("names")
    if isinstance(names, dict):  # LeRobot also allows {"axes": [...]}
        names = next(iter(names.values()), None)
    if not isinstance(names, list):
        raise GfvlaError(
            f"dataset feature {key} has no names list, so the env cannot order its entries; "
            "convert the dataset with gfvla"
        )
    return [str(n) for n in names]


def read_dataset_observation(root: str | Path) -> DatasetObservation:
    root = Path(root)
    features, fps = _features(root)
    cameras: dict[str, tuple[int, int]] = {}
    for key, ft in features.items():
        if key.startswith(IMAGES) and ft.get("dtype") in ("video", "image"):
            name = key[len(IMAGES) :]
            info = ft.get("info") or {}
            if info.get("video.is_depth_map") or ft.get("shape", [0, 0, 3])[-1] != 3:
                continue  # depth: the env renders RGB only, so it stays in `unknown`
            h, w = int(ft["shape"][0]), int(ft["shape"][1])
            cameras[name] = (h, w)
    for key, n in ((STATE, ARM_DIMS), (ACTION, ARM_DIMS)):
        shape = tuple(features.get(key, {}).get("shape", ()))
        if shape != (n,):
            raise GfvlaError(
                f"dataset {root}: {key} has shape {shape or 'none'}, env gfvla_blocks gives ({n},) "
                "(per arm x y z roll pitch yaw gripper); train on a dual-arm gfvla dataset"
            )
    env_objects = None
    if ENV_STATE in features:
        names = _vector_names(features, ENV_STATE)
        env_objects = tuple(n.rsplit(".", 1)[0] for n in names[::POSE_FIELDS])
    graph = None
    if SCENE_GRAPH in features:
        prov = _provenance(root)
        roster = prov.get("roster") or {}
        hands = [e["name"] for e in roster.get("hands", [])]
        objects = [e["name"] for e in roster.get("objects", [])]
        size = int(features[SCENE_GRAPH]["shape"][0])
        n = int(round((-8 + (64 + 16 * size) ** 0.5) / 8))  # 8N + 4N^2 = size
        if 8 * n + 4 * n * n != size or len(hands) + len(objects) > n or not hands:
            raise GfvlaError(
                f"dataset {root}: {SCENE_GRAPH} has length {size}, which is not 8N + 4N^2 for its "
                f"roster of {len(hands) + len(objects)} entities; reconvert the dataset"
            )
        graph = {
            "hands": hands,
            "objects": objects,
            "max_entities": n,
            "engine": prov.get("engine_config") or {},
        }
    handled = {STATE, ENV_STATE, SCENE_GRAPH} | {IMAGES + c for c in cameras}
    unknown = tuple(k for k in features if k.startswith("observation.") and k not in handled)
    return DatasetObservation(root, fps, cameras, env_objects, graph, unknown)
