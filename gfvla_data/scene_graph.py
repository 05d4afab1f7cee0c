"""Temporal scene graphs: per frame, hands and objects with 6D pose, and directed interaction edges.

JSON form (version `SCHEMA_VERSION`, JSON Schema in `schemas/scene_graph.schema.json`), one object per frame:

    {"schema": "gfvla.scene_graph/1", "frame_index": 12, "timestamp": 0.4,
     "nodes": [{"id": "left_hand", "kind": "hand", "label": "hand", "pose": [x, y, z, roll, pitch, yaw],
"valid": true}, ...],
     "edges": [{"source": "left_hand", "target": "red_cube", "relation": "coupled_motion", "mi": 1.23}, ...]}

Edges point from the actor to what it acts on: hand -> object for `coupled_motion` / `docked`, manipulated
object -> background object for `e_oo` / `t_oo`. A masked node has `valid: false` and `pose: null`.

The compact numeric encoding (`encode_graph`) is a fixed-size float32 vector for policies; see `GraphEncoding`.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from gfvla_data.errors import GfvlaError

SCHEMA_VERSION = "gfvla.scene_graph/1"
SCHEMA_PATH = Path(__file__).parent / "schemas" / "scene_graph.schema.json"

Relation = Literal["coupled_motion", "docked", "e_oo", "t_oo"]
RELATIONS: tuple[str, ...] = ("coupled_motion", "docked", "e_oo", "t_oo")
HO_RELATIONS: tuple[str, ...] = ("coupled_motion", "docked")
OO_RELATIONS: tuple[str, ...] = ("e_oo", "t_oo")
# Paper's tolerance for graph equality (GRA): same topology and identities, positions within 2 cm.
GRA_POSITION_TOLERANCE_M = 0.02


@dataclass(frozen=True)
class Node:
    id: str
    kind: str  # "hand" | "object"
    label: str
    pose: tuple[float, float, float, float, float, float] | None  # x y z roll pitch yaw; None when masked

    @property
    def valid(self) -> bool:
        return self.pose is not None


@dataclass(frozen=True)
class Edge:
    source: str
    target: str
    relation: str  # one of RELATIONS
    mi: float | None = None  # hand-object MI (nats) behind the edge; None for OO edges without one


@dataclass
class SceneGraph:
    frame_index: int
    timestamp: float
    nodes: list[Node]
    edges: list[Edge] = field(default_factory=list)

    def node(self, node_id: str) -> Node:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise KeyError(node_id)

    def edge_set(self) -> set[tuple[str, str, str]]:
        return {(e.source, e.target, e.relation) for e in self.edges}

    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA_VERSION,
            "frame_index": int(self.frame_index),
            "timestamp": round(float(self.timestamp), 6),
            "nodes": [
                {
                    "id": n.id,
                    "kind": n.kind,
                    "label": n.label,
                    "pose": None if n.pose is None else [round(float(v), 6) for v in n.pose],
                    "valid": n.valid,
                }
                for n in self.nodes
            ],
            "edges": [
                {
                    "source": e.source,
                    "target": e.target,
                    "relation": e.relation,
                    "mi": None if e.mi is None or not np.isfinite(e.mi) else round(float(e.mi), 6),
                }
                for e in self.edges
            ],
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), separators=(",", ":"))

    @classmethod
    def from_dict(cls, d: dict) -> SceneGraph:
        nodes = [
            Node(
                id=n["id"],
                kind=n["kind"],
                label=n["label"],
                pose=None if n.get("pose") is None else tuple(float(v) for v in n["pose"]),
            )
            for n in d["nodes"]
        ]
        edges = [
            Edge(source=e["source"], target=e["target"], relation=e["relation"], mi=e.get("mi"))
            for e in d.get("edges", [])
        ]
        return cls(
            frame_index=int(d["frame_index"]), timestamp=float(d["timestamp"]), nodes=nodes, edges=edges
        )

    @classmethod
    def from_json(cls, text: str) -> SceneGraph:
        return cls.from_dict(json.loads(text))


def graphs_equal(a: SceneGraph, b: SceneGraph, position_tol_m: float = GRA_POSITION_TOLERANCE_M) -> bool:
    """The paper's graph equality for GRA: same node identities and kinds, same directed typed edges, and
    positions within `position_tol_m` for every node that has a pose in both graphs. A node masked in one
    graph (no detection that frame) is missing data, not a wrong node, so it is not compared."""
    if a.edge_set() != b.edge_set():
        return False
    na = {n.id: n for n in a.nodes}
    nb = {n.id: n for n in b.nodes}
    if set(na) != set(nb):
        return False
    for node_id, n in na.items():
        m = nb[node_id]
        if n.kind != m.kind:
            return False
        if n.valid and m.valid and np.linalg.norm(np.subtract(n.pose[:3], m.pose[:3])) > position_tol_m:
            return False
    return True


def load_schema() -> dict:
    return json.loads(SCHEMA_PATH.read_text())


def validate_graph_dict(d: dict, where: str = "graph") -> None:
    """Validate one graph object against the JSON Schema; raise GfvlaError naming `where` on failure."""
    import jsonschema

    try:
        jsonschema.validate(d, load_schema())
    except jsonschema.ValidationError as exc:
        path = "/".join(str(p) for p in exc.absolute_path) or "<root>"
        raise GfvlaError(
            f"{where}: scene graph does not match {SCHEMA_VERSION} at {path}: {exc.message}"
        ) from None


def write_graphs_jsonl(graphs: Iterable[SceneGraph], path: str | Path) -> None:
    """Write one JSON object per line, atomically (a temporary file renamed into place)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    with open(tmp, "w") as f:
        for g in graphs:
            f.write(g.to_json())
            f.write("\n")
    tmp.replace(path)


def read_graphs_jsonl(path: str | Path) -> list[SceneGraph]:
    path = Path(path)
    graphs = []
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise GfvlaError(
            f"{path}: cannot read scene graphs ({exc.strerror}); pass a .jsonl written by 'gfvla graph'"
        ) from None
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            graphs.append(SceneGraph.from_json(line))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise GfvlaError(
                f"{path}:{i}: not a scene-graph line ({type(exc).__name__}: {exc}); regenerate it with "
                "'gfvla graph'"
            ) from None
    return graphs


# ------------------------------------------------------------------------------------------------------------
# Compact numeric encoding for policies.


@dataclass(frozen=True)
class GraphEncoding:
    """Fixed-size float32 layout of a scene graph over a fixed entity list (hands first, then objects).

    For N entities (N = max_entities, padded with zeros; entity order is the tracks' order), the vector is:
      [0 : 8N]           per entity: x, y, z, sin(yaw), cos(yaw), valid, is_hand, is_object
      [8N : 8N + 4N^2]   adjacency, relation-major: for relation r in RELATIONS order, an N x N 0/1 matrix
                         (row = source entity, column = target entity), flattened row-major
    Total length 8N + 4N^2 (N = 12: 672). Orientation is reduced to yaw because table-top blocks rest flat;
    the full pose stays in the JSON form.
    """

    entity_ids: tuple[str, ...]
    max_entities: int

    @property
    def size(self) -> int:
        n = self.max_entities
        return 8 * n + len(RELATIONS) * n * n

    def names(self) -> list[str]:
        n = self.max_entities
        ids = list(self.entity_ids) + [f"pad{i}" for i in range(len(self.entity_ids), n)]
        out = [
            f"{e}.{f}"
            for e in ids
            for f in ("x", "y", "z", "sin_yaw", "cos_yaw", "valid", "is_hand", "is_object")
        ]
        out += [f"{r}.{s}->{t}" for r in RELATIONS for s in ids for t in ids]
        return out


def make_encoding(entity_ids: Iterable[str], max_entities: int | None = None) -> GraphEncoding:
    ids = tuple(entity_ids)
    n = len(ids) if max_entities is None else max_entities
    if len(ids) > n:
        raise GfvlaError(
            f"scene graph has {len(ids)} entities but the encoding holds {n}; raise max_entities"
        )
    return GraphEncoding(entity_ids=ids, max_entities=n)


def encode_graph(graph: SceneGraph, enc: GraphEncoding) -> np.ndarray:
    n = enc.max_entities
    vec = np.zeros(enc.size, dtype=np.float32)
    slot = {e: i for i, e in enumerate(enc.entity_ids)}
    for node in graph.nodes:
        i = slot.get(node.id)
        if i is None:
            raise GfvlaError(
                f"scene graph node {node.id!r} is not in the encoding's entities {list(enc.entity_ids)}"
            )
        base = 8 * i
        if node.valid:
            x, y, z, _, _, yaw = node.pose
            vec[base : base + 6] = (x, y, z, np.sin(yaw), np.cos(yaw), 1.0)
        vec[base + 6] = node.kind == "hand"
        vec[base + 7] = node.kind == "object"
    adj = vec[8 * n :].reshape(len(RELATIONS), n, n)
    for e in graph.edges:
        if e.source not in slot or e.target not in slot or e.relation not in RELATIONS:
            raise GfvlaError(
                f"scene graph frame {graph.frame_index}: edge {e.source}->{e.target} ({e.relation}) "
                f"does not fit the encoding's entities {list(enc.entity_ids)} and relations {list(RELATIONS)}"
            )
        adj[RELATIONS.index(e.relation), slot[e.source], slot[e.target]] = 1.0
    return vec


def decode_edges(vec: np.ndarray, enc: GraphEncoding) -> set[tuple[str, str, str]]:
    """Edges of an encoded graph (the inverse of the adjacency part of `encode_graph`)."""
    n = enc.max_entities
    adj = np.asarray(vec[8 * n :]).reshape(len(RELATIONS), n, n)
    out = set()
    for r, s, t in zip(*np.nonzero(adj > 0.5)):
        out.add((enc.entity_ids[s], enc.entity_ids[t], RELATIONS[r]))
    return out
