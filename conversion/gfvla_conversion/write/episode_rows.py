"""One episode and its engine `Analysis` -> the rows of an enriched LeRobot dataset (`gfvla.dataset/1`):
per-frame `add_frame` dicts, the language rows, the provenance. Pure: no file is read or written here
(`writer.py` does the LeRobot I/O)."""

from __future__ import annotations

import dataclasses
import functools
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from gfvla_conversion.common import schema as S
from gfvla_conversion.common.episode import CameraCalibration, SourceEpisode
from gfvla_data.errors import GfvlaError
from gfvla_data.plan_text import plan_text
from gfvla_data.scene_graph import SceneGraph, encode_graph
from gfvla_data.tracks import Tracks

NO_CAMERA = ""  # a camera-agnostic language row (LeRobot's schema says null; see language_rows)


class AnalysisLike(Protocol):
    """What the writer reads of `gfvla_data.pipeline.Analysis`."""

    features: (
        Any  # InfoFeatures: entropy (T,E,A), ho_mi (T,H,O), ho_distance (T,H,O), oo_* (T,O,O); hands/objects
    )
    labels: Any  # FrameLabels: hands, objects, ho_relation/ho_object/oo_relation/oo_object (T,H)
    graphs: list[SceneGraph]
    segmentation: Any  # Segmentation: hands, primitives, subtasks, to_dict()
    plan: Any  # .to_dict() -> gfvla.plan/1


def _versions() -> dict:
    return dict(_installed_versions())


@functools.cache
def _installed_versions() -> tuple[tuple[str, str | None], ...]:
    """gfvla's and LeRobot's installed versions, looked up once per process: `importlib.metadata` scans every
    distribution on sys.path, and beside LeRobot's busy encoder threads each of its many small file operations
    waits for the interpreter lock."""
    from importlib.metadata import PackageNotFoundError, version

    out = []
    for dist in ("gfvla", "lerobot"):
        try:
            out.append((dist, version(dist)))
        except PackageNotFoundError:
            out.append((dist, None))
    return tuple(out)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    return str(value)


def dumps(value: Any) -> str:
    return json.dumps(value, default=_jsonable, separators=(",", ":"), sort_keys=False)


def plan_dict(analysis: AnalysisLike) -> dict:
    plan = analysis.plan
    d = plan.to_dict() if hasattr(plan, "to_dict") else dict(plan or {})
    if not d:
        raise GfvlaError(
            "analysis has no plan; run the engine's planner (gfvla_data.pipeline.analyze) before writing"
        )
    return d


def language_rows(analysis: AnalysisLike, fps: float, plan: dict) -> list[dict]:
    """`language_persistent` rows: the plan at t=0, then subtasks and motions (primitives) at their start."""

    # camera "" and tool_calls [] where LeRobot's schema has null: lerobot-dataset-viz 0.6.1 batches samples
    # with torch's default_collate, which refuses None (an annotated dataset with nulls cannot be visualized).
    def row(style: str, content: str, frame: int) -> dict:
        return {
            "role": "assistant",
            "content": content,
            "style": style,
            "timestamp": float(np.float32(frame / fps)),
            "camera": NO_CAMERA,
            "tool_calls": [],
        }

    rows = [row("plan", plan_text(plan), 0)]
    rows += [row("subtask", s.description, s.start_frame) for s in analysis.segmentation.subtasks]
    rows += [row("motion", p.description, p.start_frame) for p in analysis.segmentation.primitives]
    rows.sort(key=lambda r: (r["timestamp"], r["style"]))  # the order lerobot-annotate writes
    return rows


@dataclass
class _Slots:
    """Where the episode's entities sit in the roster."""

    entity: np.ndarray  # (E_ep,) roster entity index of each tracks entity
    hand: np.ndarray  # (H_ep,) roster hand index of each features.hands entry
    obj: np.ndarray  # (O_ep,) roster object index of each features.objects entry


def _slots(source: Any, tracks: Tracks, analysis: AnalysisLike, roster: S.Roster) -> _Slots:
    names = tracks.names
    where = {n: i for i, n in enumerate(roster.names)}
    missing = [n for n in names if n not in where]
    if missing:
        raise GfvlaError(
            f"{source}: entities {missing} are not in the dataset roster {roster.names}; "
            "add them to 'entities:' in the recipe"
        )
    for e in tracks.entities:
        if (e.kind == "hand") != (where[e.name] < len(roster.hands)):
            raise GfvlaError(
                f"{source}: entity {e.name!r} is a {e.kind} here but not in the roster; "
                "fix its kind in the recipe or the tracks"
            )
    nh = len(roster.hands)
    return _Slots(
        entity=np.array([where[n] for n in names], dtype=np.int64),
        hand=np.array([where[names[i]] for i in analysis.features.hands], dtype=np.int64),
        obj=np.array([where[names[i]] - nh for i in analysis.features.objects], dtype=np.int64),
    )


def _defined(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float32)
    return np.where(np.isfinite(x), x, np.float32(S.UNDEFINED))


def _check_cover(src: Any, t: int, checks: dict[str, bool]) -> None:
    for what, ok in checks.items():
        if not ok:
            raise GfvlaError(
                f"{src}: {what} do not cover the episode's {t} frames; the reader must put every "
                "stream on the episode's frame grid"
            )


def _check_lengths(episode: SourceEpisode, analysis: AnalysisLike, spec: S.DatasetSpec) -> None:
    t = episode.num_frames
    src = episode.source
    if abs(episode.fps - spec.fps) > 1e-6:
        raise GfvlaError(
            f"{src}: episode is at {episode.fps} fps but the dataset at {spec.fps}; resample the "
            "source or convert it into a dataset of its own fps"
        )
    _check_cover(
        src,
        t,
        {
            "state": episode.state.shape == (t, len(S.DUAL_ARM_NAMES)),
            "action": episode.action.shape == (t, len(S.DUAL_ARM_NAMES)),
            "tracks": episode.tracks.num_frames == t,
            "analysis features": analysis.features.entropy.shape[0] == t,
            "scene graphs": len(analysis.graphs) == t,
        },
    )
    for what, arr in (("state", episode.state), ("action", episode.action)):
        bad = np.flatnonzero(~np.isfinite(np.asarray(arr, dtype=np.float64)).all(axis=1))
        if len(bad):
            raise GfvlaError(
                f"{src}: {what} is NaN/inf at frame {int(bad[0])}; policies normalize it, so the "
                "reader must fill or drop such frames"
            )
    want = {c.name: c for c in spec.cameras}
    if set(episode.cameras) != set(want):
        raise GfvlaError(
            f"{src}: cameras {sorted(episode.cameras)} differ from the dataset's {sorted(want)}; "
            "convert sources with the same cameras together"
        )
    for name, cam in want.items():
        stream = episode.cameras[name]
        if (stream.height, stream.width) != (cam.height, cam.width) or len(stream) != t:
            raise GfvlaError(
                f"{src}: camera {name!r} gives {len(stream)} frames of {stream.height}x{stream.width}, "
                f"the dataset needs {t} of {cam.height}x{cam.width}; resize or re-align it"
            )
        if cam.depth and (name not in episode.depth or len(episode.depth[name]) != t):
            raise GfvlaError(
                f"{src}: camera {name!r} has no depth stream of {t} frames but the dataset declares "
                "one; convert depth-less sources into a separate dataset"
            )


def frame_rows(
    episode: SourceEpisode, analysis: AnalysisLike, spec: S.DatasetSpec, constants: dict[str, str]
) -> Iterator[dict]:
    """Every column of every frame of one episode, in order (images pulled lazily from the frame sources): the
    recorded ones (`recorded_rows`), the engine's (`graph_rows`) and the episode's constants."""
    graphs = graph_rows(episode.source, episode.tracks, analysis, spec)
    for row, graph_row in zip(recorded_rows(episode, analysis, spec), graphs, strict=True):
        task = row.pop("task")
        yield {
            S.STATE: row.pop(S.STATE),
            S.ACTION: row.pop(S.ACTION),
            **graph_row,
            **constants,
            "task": task,
            **row,
        }


def recorded_rows(episode: SourceEpisode, analysis: AnalysisLike, spec: S.DatasetSpec) -> Iterator[dict]:
    """The `add_frame` dicts of one episode: state, action, task and the cameras (images pulled lazily from
    the frame sources), once the episode, its analysis and the dataset are checked to agree (here, before the
    first row). The engine's columns go in after `finalize` (`graph_columns`)."""
    _check_lengths(episode, analysis, spec)
    return _recorded_rows(episode, spec)


def _recorded_rows(episode: SourceEpisode, spec: S.DatasetSpec) -> Iterator[dict]:
    cams = {c.name: iter(episode.cameras[c.name]) for c in spec.cameras}
    depths = {c.name: iter(episode.depth[c.name]) for c in spec.cameras if c.depth}
    for t in range(episode.num_frames):
        row = {
            S.STATE: np.asarray(episode.state[t], dtype=np.float32),
            S.ACTION: np.asarray(episode.action[t], dtype=np.float32),
            "task": episode.instruction or "",
        }
        for c in spec.cameras:
            row[c.key] = next(cams[c.name])
            if c.depth:
                d = np.asarray(next(depths[c.name]))
                row[c.depth_key] = d[:, :, None] if d.ndim == 2 else d
        yield row


@dataclass(frozen=True)
class GraphColumns:
    """One episode's engine columns: `numeric` (feature -> (frames, width) array, or (frames,) for a width-1
    feature, in the dtype `build_features` declares) and one scene-graph JSON per frame."""

    numeric: dict[str, np.ndarray]
    scene_graphs: list[str]


def graph_rows(source: Any, tracks: Tracks, analysis: AnalysisLike, spec: S.DatasetSpec) -> Iterator[dict]:
    """Per frame, the columns the engine's analysis of `tracks` gives (object poses, graph encoding, gf.*), in
    roster order; `source` names the episode in errors. A dataset that already has state, action and cameras
    (`gfvla enrich`) takes only these."""
    cols = graph_columns(source, tracks, analysis, spec)
    for t, graph in enumerate(cols.scene_graphs):
        row = {k: np.atleast_1d(v[t]) for k, v in cols.numeric.items()}
        yield {
            S.ENV_STATE: row.pop(S.ENV_STATE),
            S.GRAPH_ENCODING: row.pop(S.GRAPH_ENCODING),
            S.GF_SCENE_GRAPH: graph,
            **row,
        }


def graph_columns(source: Any, tracks: Tracks, analysis: AnalysisLike, spec: S.DatasetSpec) -> GraphColumns:
    """The engine's columns of one episode as whole arrays (what `graph_rows` gives frame by frame)."""
    t_count = tracks.num_frames
    _check_cover(
        source,
        t_count,
        {
            "analysis features": analysis.features.entropy.shape[0] == t_count,
            "scene graphs": len(analysis.graphs) == t_count,
        },
    )
    r = spec.roster
    sl = _slots(source, tracks, analysis, r)
    nh, no, ne = len(r.hands), len(r.objects), len(r.entities)
    f = analysis.features
    a_count = len(spec.axes)
    if f.entropy.shape[2] != a_count:
        raise GfvlaError(
            f"{source}: the engine used {f.entropy.shape[2]} axes but the dataset {a_count}; "
            "use the same 'planar' setting for the engine and the dataset"
        )

    # Information arrays scattered into roster order; absent entities keep the UNDEFINED sentinel.
    entropy = np.full((t_count, ne, a_count), S.UNDEFINED, np.float32)
    entropy[:, sl.entity] = _defined(f.entropy)
    ho = {name: np.full((t_count, nh, no), S.UNDEFINED, np.float32) for name in ("mi", "dist")}
    ho["mi"][:, sl.hand[:, None], sl.obj[None, :]] = _defined(f.ho_mi)
    ho["dist"][:, sl.hand[:, None], sl.obj[None, :]] = _defined(f.ho_distance)
    oo = {name: np.full((t_count, no, no), S.UNDEFINED, np.float32) for name in ("dist", "ent")}
    oo["dist"][:, sl.obj[:, None], sl.obj[None, :]] = _defined(f.oo_distance)
    oo["ent"][:, sl.obj[:, None], sl.obj[None, :]] = _defined(f.oo_distance_entropy)

    # Relations: codes as the engine's, object slots re-based from the engine's object list onto the roster's.
    lab = analysis.labels
    lab_hand = np.array([sl.entity[h] for h in lab.hands], dtype=np.int64)
    lab_obj = np.array([sl.entity[o] - nh for o in lab.objects], dtype=np.int64)
    rel = np.zeros((t_count, nh, 4), np.int64)
    rel[:, :, 1] = rel[:, :, 3] = -1

    def reslot(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.int64)
        return np.where(x >= 0, lab_obj[np.clip(x, 0, None)] if len(lab_obj) else -1, -1)

    rel[:, lab_hand, 0] = lab.ho_relation
    rel[:, lab_hand, 1] = reslot(lab.ho_object)
    rel[:, lab_hand, 2] = lab.oo_relation
    rel[:, lab_hand, 3] = reslot(lab.oo_object)

    seg = analysis.segmentation
    prim_ep, sub_ep = seg.frame_indices()
    seg_hand = np.array([r.hand_names.index(h) for h in seg.hands], dtype=np.int64)
    prim = np.full((t_count, nh), -1, np.int64)
    sub = np.full((t_count, nh), -1, np.int64)
    prim[:, seg_hand] = prim_ep
    sub[:, seg_hand] = sub_ep

    # Object poses for observation.environment_state; masked -> 0 (validity is in observation.scene_graph).
    tr = tracks
    pose = np.concatenate([tr.position, tr.orientation], axis=2)
    env = np.zeros((t_count, no, 6), np.float32)
    obj_cols = [j for j, e in enumerate(tr.entities) if e.kind == "object"]
    env[:, sl.entity[obj_cols] - nh] = np.where(tr.valid[:, obj_cols, None], pose[:, obj_cols], 0.0)

    enc = r.encoding()
    graphs = analysis.graphs[:t_count]
    encoding = (
        np.stack([np.asarray(encode_graph(g, enc), dtype=np.float32) for g in graphs])
        if t_count
        else np.zeros((0, enc.size), np.float32)
    )
    numeric = {
        S.ENV_STATE: env.reshape(t_count, -1),
        S.GRAPH_ENCODING: encoding,
        S.GF_ENTROPY: entropy.reshape(t_count, -1),
        S.GF_MI: ho["mi"].reshape(t_count, -1),
        S.GF_HO_DISTANCE: ho["dist"].reshape(t_count, -1),
        S.GF_OO_DISTANCE: oo["dist"].reshape(t_count, -1),
        S.GF_OO_DISTANCE_ENTROPY: oo["ent"].reshape(t_count, -1),
        S.GF_RELATION: rel.reshape(t_count, -1),
        S.GF_PRIMITIVE_INDEX: prim,
        S.GF_SUBTASK_INDEX: sub,
    }
    # a width-1 feature is a scalar column in LeRobot's files (`datasets.Value`), one value per frame
    numeric = {k: v.reshape(t_count) if v.shape[1:] == (1,) else v for k, v in numeric.items()}
    return GraphColumns(numeric, [g.to_json() for g in graphs])


@dataclass
class Origin:
    """Where an episode's frames came from, as its `gf.provenance` says."""

    source: str
    source_sha256: str
    kind: str  # "demo" | "trial" | "recorded" (an existing dataset's episode, `gfvla enrich`)
    perception: str
    entities: list[str]
    alignment: list = field(default_factory=list)  # StreamAlignment
    detection_rate: dict[str, float] = field(default_factory=dict)
    calibration: dict[str, CameraCalibration] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)

    @classmethod
    def of(cls, episode: SourceEpisode) -> Origin:
        return cls(
            str(episode.source),
            episode.source_sha256,
            episode.kind,
            episode.perception,
            episode.tracks.names,
            episode.alignment,
            episode.detection_rate,
            episode.calibration,
            episode.metadata,
        )


def provenance(origin: Origin | SourceEpisode, spec: S.DatasetSpec, engine_config: Any) -> dict:
    o = origin if isinstance(origin, Origin) else Origin.of(origin)
    cfg = engine_config.to_dict() if hasattr(engine_config, "to_dict") else engine_config
    v = _versions()
    return {
        "schema": S.PROVENANCE_SCHEMA,
        "dataset_schema": S.DATASET_SCHEMA,
        "source": o.source,
        "source_sha256": o.source_sha256,
        "kind": o.kind,
        "converter": {"name": "gfvla", "version": v["gfvla"]},
        "lerobot": v["lerobot"],
        "perception": o.perception,
        "engine_config": cfg,
        "roster": spec.roster.to_dict(),
        "entities": o.entities,
        "alignment": [dataclasses.asdict(a) for a in o.alignment],
        "detection_rate": o.detection_rate,
        # Camera intrinsics and extrinsics (the viewer draws the frusta from these).
        "calibration": {
            cam: {
                "width": c.width,
                "height": c.height,
                "fx": c.fx,
                "fy": c.fy,
                "cx": c.cx,
                "cy": c.cy,
                "distortion": list(c.distortion),
                # null when unknown (the viewer then draws no frustum), never a guessed identity
                "T_world_camera": None if c.T_world_camera is None else np.asarray(c.T_world_camera).tolist(),
                "extrinsics": c.extrinsics,
                "depth_scale_m": c.depth_scale_m,
            }
            for cam, c in o.calibration.items()
        },
        "metadata": o.metadata,
        **({"extra": spec.extra} if spec.extra else {}),
    }


def episode_constants(
    origin: Origin | SourceEpisode, analysis: AnalysisLike, spec: S.DatasetSpec, engine_config: Any
) -> dict[str, str]:
    """The columns constant over an episode: its plan, segments and provenance as JSON."""
    return {
        S.GF_PLAN: dumps(plan_dict(analysis)),
        S.GF_SEGMENTS: dumps(analysis.segmentation.to_dict()),
        S.GF_PROVENANCE: dumps(provenance(origin, spec, engine_config)),
    }


def spec_for(episode: SourceEpisode, roster: S.Roster, **options: Any) -> S.DatasetSpec:
    """A DatasetSpec whose cameras (and depth) are those of `episode`; `options` go to DatasetSpec."""
    cams = tuple(
        S.CameraSpec(name, src.height, src.width, depth=name in episode.depth)
        for name, src in sorted(episode.cameras.items())
    )
    return S.DatasetSpec(roster=roster, fps=int(round(episode.fps)), cameras=cams, **options)
