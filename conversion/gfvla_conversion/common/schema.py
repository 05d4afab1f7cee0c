"""The enriched dataset's schema (`gfvla.dataset/1`): feature names, the entity roster, the LeRobot features dict.

One place decides every column name and shape, so the writer, the validator and the docs
(`docs/dataset_schema.md`) cannot drift apart. Nothing here touches the disk.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from gfvla_conversion.common.episode import DUAL_ARM_NAMES
from gfvla_data.errors import GfvlaError
from gfvla_data.scene_graph import GraphEncoding, make_encoding
from gfvla_data.tracks import Entity, Tracks

DATASET_SCHEMA = "gfvla.dataset/1"
PROVENANCE_SCHEMA = "gfvla.provenance/1"
PLAN_SCHEMA = "gfvla.plan/1"
SEGMENTS_SCHEMA = "gfvla.segments/1"
DEFAULT_ROBOT_TYPE = "gfvla_dual_arm"

# LeRobot features (reach policies).
STATE = "observation.state"
ACTION = "action"
ENV_STATE = "observation.environment_state"
GRAPH_ENCODING = "observation.scene_graph"
IMAGE_PREFIX = "observation.images."
DEPTH_SUFFIX = "_depth"

# gfvla columns: outside `observation.`, so LeRobot stores and loads them but never hands them to a policy.
GF_SCENE_GRAPH = "gf.scene_graph"
GF_ENTROPY = "gf.entropy"
GF_MI = "gf.mi"
GF_HO_DISTANCE = "gf.ho_distance"
GF_OO_DISTANCE = "gf.oo_distance"
GF_OO_DISTANCE_ENTROPY = "gf.oo_distance_entropy"
GF_RELATION = "gf.relation"
GF_PRIMITIVE_INDEX = "gf.primitive_index"
GF_SUBTASK_INDEX = "gf.subtask_index"
GF_PLAN = "gf.plan"
GF_SEGMENTS = "gf.segments"
GF_PROVENANCE = "gf.provenance"
GF_STRING_COLUMNS = (GF_SCENE_GRAPH, GF_PLAN, GF_SEGMENTS, GF_PROVENANCE)
# Written once per episode and repeated on every frame (the DROID pattern: every LeRobot tool keeps them).
GF_EPISODE_CONSTANT = (GF_PLAN, GF_SEGMENTS, GF_PROVENANCE)
# The engine's numeric columns (episode_rows.graph_columns), which the writer sets after LeRobot's finalize
# with the statistics LeRobot's own functions compute for them.
ENGINE_NUMERIC_COLUMNS = (
    ENV_STATE,
    GRAPH_ENCODING,
    GF_ENTROPY,
    GF_MI,
    GF_HO_DISTANCE,
    GF_OO_DISTANCE,
    GF_OO_DISTANCE_ENTROPY,
    GF_RELATION,
    GF_PRIMITIVE_INDEX,
    GF_SUBTASK_INDEX,
)

# Episode-level columns of meta/episodes, derived from the per-frame constants (re-applied by `gfvla
# restore-meta` after `lerobot-edit-dataset delete_episodes / split`, which drop them).
EP_COLUMNS = (
    "gf.schema",
    "gf.kind",
    "gf.source",
    "gf.source_sha256",
    "gf.perception",
    "gf.success",
    "gf.num_subtasks",
    "gf.num_primitives",
    "gf.plan",
)

# Undefined information values (a window without a valid sample) are stored as this sentinel instead of NaN:
# entropies, MIs and distances are never negative, and NaN would poison meta/stats.json (non-standard JSON).
UNDEFINED = -1.0
# Per-hand fields of gf.relation; codes are gfvla_data.interactions' (0 none, 1 coupled_motion, 2 docked,
# 3 e_oo, 4 t_oo); object slots index the roster's objects, -1 = none.
RELATION_FIELDS = ("ho_relation", "ho_object", "oo_relation", "oo_object")
POSE_FIELDS = ("x", "y", "z", "roll", "pitch", "yaw")


# The converters' video codec: h264 encodes ~5x faster than LeRobot's default libsvtav1 (`--vcodec libsvtav1`).
DEFAULT_VCODEC = "h264"


@dataclass(frozen=True)
class RosterEntity:
    name: str
    kind: str  # "hand" | "object"
    label: str


@dataclass(frozen=True)
class Roster:
    """The dataset-wide entity order of every fixed-size feature: hands first, then objects.

    Episodes may hold a subset (absent entities are padded: invalid, zero pose, `UNDEFINED` information).
    """

    hands: tuple[RosterEntity, ...]
    objects: tuple[RosterEntity, ...]
    max_entities: int | None = None  # graph-encoding capacity; None = exactly the roster

    def __post_init__(self) -> None:
        names = [e.name for e in self.entities]
        if not self.hands or not self.objects:
            raise GfvlaError(
                f"roster {names}: needs at least one hand and one object; list them under 'entities:'"
            )
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise GfvlaError(f"roster: entity name(s) {dup} appear twice; give every entity one unique name")
        bad = [n for n in names if "/" in n]
        if bad:
            raise GfvlaError(
                f"roster: entity name(s) {bad} contain '/'; LeRobot feature names cannot hold it"
            )

    @property
    def entities(self) -> tuple[RosterEntity, ...]:
        return self.hands + self.objects

    @property
    def names(self) -> list[str]:
        return [e.name for e in self.entities]

    @property
    def hand_names(self) -> list[str]:
        return [e.name for e in self.hands]

    @property
    def object_names(self) -> list[str]:
        return [e.name for e in self.objects]

    def encoding(self) -> GraphEncoding:
        return make_encoding(self.names, self.max_entities)

    def to_dict(self) -> dict:
        return {
            "hands": [{"name": e.name, "label": e.label} for e in self.hands],
            "objects": [{"name": e.name, "label": e.label} for e in self.objects],
            "max_entities": self.max_entities,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Roster:
        return cls(
            hands=tuple(RosterEntity(e["name"], "hand", e.get("label", "hand")) for e in d["hands"]),
            objects=tuple(RosterEntity(e["name"], "object", e.get("label", e["name"])) for e in d["objects"]),
            max_entities=d.get("max_entities"),
        )

    @classmethod
    def union(
        cls, sources: Iterable[tuple[str, Iterable[Entity]]], max_entities: int | None = None
    ) -> Roster:
        """The union of the entities of several sources (`(where, entities)` each), in first-seen order; an
        entity keeps the label it was first seen with. One name that is a hand in one source and an object in
        another is refused."""
        seen: dict[str, tuple[RosterEntity, str]] = {}
        for where, entities in sources:
            for e in entities:
                prev = seen.get(e.name)
                if prev is not None and prev[0].kind != e.kind:
                    raise GfvlaError(
                        f"{where}: entity {e.name!r} is a {e.kind} here but a {prev[0].kind} in "
                        f"{prev[1]}; rename one of them or pass --entities"
                    )
                seen.setdefault(e.name, (RosterEntity(e.name, e.kind, e.label), where))
        ents = [e for e, _ in seen.values()]
        return cls(
            hands=tuple(e for e in ents if e.kind == "hand"),
            objects=tuple(e for e in ents if e.kind == "object"),
            max_entities=max_entities,
        )

    @classmethod
    def from_tracks(cls, *tracks: Tracks, max_entities: int | None = None) -> Roster:
        """The union of the entities of some tracks, in first-seen order."""
        return cls.union(((str(tr.source), tr.entities) for tr in tracks), max_entities=max_entities)


@dataclass(frozen=True)
class CameraSpec:
    """One camera stream: `observation.images.<name>` (RGB), plus `<name>_depth` when it has depth."""

    name: str
    height: int
    width: int
    depth: bool = False

    @property
    def key(self) -> str:
        return IMAGE_PREFIX + self.name

    @property
    def depth_key(self) -> str:
        return IMAGE_PREFIX + self.name + DEPTH_SUFFIX


@dataclass(frozen=True)
class DatasetSpec:
    """Everything fixed for a whole dataset: what `LeRobotDataset.create` needs plus the roster."""

    roster: Roster
    fps: int
    cameras: tuple[CameraSpec, ...] = ()
    planar: bool = False  # engine axes: x, y (True) or x, y, z
    robot_type: str = DEFAULT_ROBOT_TYPE
    use_videos: bool = True
    vcodec: str = DEFAULT_VCODEC
    extra: dict = field(default_factory=dict)  # free-form, copied into provenance

    @property
    def axes(self) -> tuple[str, ...]:
        return ("x", "y") if self.planar else ("x", "y", "z")


def _vec(dtype: str, names: list[str]) -> dict:
    return {"dtype": dtype, "shape": (len(names),), "names": names}


def _string() -> dict:
    return {"dtype": "string", "shape": (1,), "names": None}


def pair_names(a: list[str], b: list[str]) -> list[str]:
    return [f"{x}.{y}" for x in a for y in b]


def build_features(spec: DatasetSpec) -> dict[str, dict]:
    """The LeRobot `features` dict of the enriched schema (see docs/dataset_schema.md)."""
    r = spec.roster
    feats: dict[str, dict] = {}
    visual = "video" if spec.use_videos else "image"
    for cam in spec.cameras:
        if "/" in cam.name or not cam.name:
            raise GfvlaError(
                f"camera name {cam.name!r}: must be non-empty without '/'; rename it in the recipe"
            )
        feats[cam.key] = {
            "dtype": visual,
            "shape": (cam.height, cam.width, 3),
            "names": ["height", "width", "channels"],
        }
        if cam.depth:
            feats[cam.depth_key] = {
                "dtype": visual,
                "shape": (cam.height, cam.width, 1),
                "names": ["height", "width", "channels"],
                "info": {"is_depth_map": True},
            }
    feats[STATE] = _vec("float32", list(DUAL_ARM_NAMES))
    feats[ACTION] = _vec("float32", list(DUAL_ARM_NAMES))
    feats[ENV_STATE] = _vec("float32", [f"{o}.{f}" for o in r.object_names for f in POSE_FIELDS])
    feats[GRAPH_ENCODING] = _vec("float32", r.encoding().names())

    feats[GF_SCENE_GRAPH] = _string()
    feats[GF_ENTROPY] = _vec("float32", [f"{e}.{a}" for e in r.names for a in spec.axes])
    feats[GF_MI] = _vec("float32", pair_names(r.hand_names, r.object_names))
    feats[GF_HO_DISTANCE] = _vec("float32", pair_names(r.hand_names, r.object_names))
    feats[GF_OO_DISTANCE] = _vec("float32", pair_names(r.object_names, r.object_names))
    feats[GF_OO_DISTANCE_ENTROPY] = _vec("float32", pair_names(r.object_names, r.object_names))
    feats[GF_RELATION] = _vec("int64", [f"{h}.{f}" for h in r.hand_names for f in RELATION_FIELDS])
    feats[GF_PRIMITIVE_INDEX] = _vec("int64", list(r.hand_names))
    feats[GF_SUBTASK_INDEX] = _vec("int64", list(r.hand_names))
    for key in GF_EPISODE_CONSTANT:
        feats[key] = _string()
    return feats


def gf_feature_keys(features: dict) -> list[str]:
    return [k for k in features if k.startswith("gf.")]
