"""Pure: one `Episode` -> the `Series` rerun shows (everything except camera images).

A `Series` is one entity's rows in columnar form: the archetype, its component arrays and the episode rows
they belong to. `log_episode` sends each with `rr.send_columns`; `Series.row(i)` rebuilds row i as an
archetype for `rr.log` (the benchmark's frame-by-frame baseline logs exactly the same data).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr

from gfvla_data.interactions import COUPLED_MOTION, DOCKED, E_OO, RELATION_CODES, T_OO
from gfvla_data.palette import (
    NO_RELATION_COLOR,
    RELATION_COLORS,
    RELATION_LABELS,
    UNKNOWN_OBJECT_COLOR,
    hand_color,
    hand_object_color,
    pair_color,
    rgb,
)
from gfvla_data.scene_graph import SceneGraph
from gfvla_viewer.plan_view import plan_markdown
from gfvla_viewer.reader import Episode
from gfvla_viewer.shapes import object_look

UNDEFINED = -1.0  # gfvla.dataset/1's sentinel for an information value without samples
HAND_RADIUS_M = 0.03
SKIPPED_VECTORS = ("observation.scene_graph",)  # the policy encoding: the graph view shows it readably
MAX_SERIES_WIDTH = 64  # wider numeric features (embeddings ...) are not plotted


RELATION_RGB = {code: rgb(c) for code, c in RELATION_COLORS.items()}  # the figure's colours


@dataclass
class Series:
    """One entity's rows. Ragged fields (several instances per row: nodes, edges) are flattened, with
    `lengths` giving the instance count of every row; otherwise field arrays have one entry per row."""

    path: str
    archetype: type
    rows: np.ndarray  # (R,) positions into the episode's frames
    fields: dict[str, Any]
    lengths: np.ndarray | None = None
    static: list = field(default_factory=list)  # archetypes logged once: names, colours, shape sizes

    def columns(self):
        cols = self.archetype.columns(**self.fields)
        return cols.partition(self.lengths) if self.lengths is not None else cols

    def row(self, i: int):
        if self.lengths is None:
            return self.archetype.from_fields(**{k: v[i] for k, v in self.fields.items()})
        start = int(self.lengths[:i].sum())
        stop = start + int(self.lengths[i])
        return self.archetype.from_fields(**{k: v[start:stop] for k, v in self.fields.items()})


def _all_rows(ep: Episode) -> np.ndarray:
    return np.arange(ep.num_frames)


def defined(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return np.where(x == UNDEFINED, np.nan, x)


def _change_rows(keys: list) -> np.ndarray:
    """Rows where `keys` differs from the previous row (always row 0): latest-at shows the value until the next."""
    return np.array([i for i, k in enumerate(keys) if i == 0 or k != keys[i - 1]], dtype=np.int64)


def scalar_series(
    path: str,
    values: np.ndarray,
    names: list[str],
    rows: np.ndarray | None = None,
    colors: list | None = None,
) -> Series:
    rows = np.arange(len(values)) if rows is None else rows
    static = [rr.SeriesLines(names=names, colors=colors)]
    return Series(path, rr.Scalars, rows, {"scalars": np.asarray(values, dtype=np.float64)}, static=static)


# ------------------------------------------------------------------------------------------------------------
# Any LeRobot dataset: state, action and other vectors; tasks and language rows.


def vector_series(ep: Episode) -> list[Series]:
    out = []
    for key, values in ep.vectors.items():
        if key.startswith("gf.") or key in SKIPPED_VECTORS or values.shape[1] > MAX_SERIES_WIDTH:
            continue
        names = ep.meta.names(key)
        if not names or len(names) != values.shape[1]:
            names = [f"{key}[{i}]" for i in range(values.shape[1])]
        out.append(scalar_series(key.replace(".", "/"), values, names))
    return out


def language_series(ep: Episode) -> list[Series]:
    out = []
    if ep.tasks:
        rows = _change_rows(ep.tasks)
        out.append(
            Series(
                "task",
                rr.TextDocument,
                rows,
                {"text": [ep.tasks[i] for i in rows], "media_type": ["text/plain"] * len(rows)},
            )
        )
    by_style: dict[str, list[dict]] = {}
    for r in ep.language:
        by_style.setdefault(r.get("style") or "language", []).append(r)
    fps = ep.meta.fps
    for style, items in by_style.items():
        items.sort(key=lambda r: r.get("timestamp") or 0.0)
        rows = np.array(
            [min(ep.num_frames - 1, int(round((r.get("timestamp") or 0.0) * fps))) for r in items]
        )
        out.append(
            Series(
                f"language/{style}",
                rr.TextLog,
                rows,
                {"text": [r.get("content") or "" for r in items], "level": [style] * len(items)},
            )
        )
    return out


# ------------------------------------------------------------------------------------------------------------
# gfvla columns.


@dataclass(frozen=True)
class GfContext:
    """What the gf.* columns mean for this episode: the roster, the engine's axes and thresholds."""

    hands: list[str]
    objects: list[str]
    present: set[str]  # entities of this episode (the rest of the roster is padding)
    labels: dict[str, str]  # roster name -> label ("cube", "gripper", ...)
    axes: list[str]
    config: dict
    segments: dict
    plan: dict


def gf_context(ep: Episode) -> GfContext:
    prov = json.loads(ep.strings["gf.provenance"][0])
    roster = prov["roster"]
    hands = [e["name"] for e in roster["hands"]]
    objects = [e["name"] for e in roster["objects"]]
    entropy_names = ep.meta.names("gf.entropy") or []
    axes = list(dict.fromkeys(n.rsplit(".", 1)[1] for n in entropy_names)) or ["x", "y", "z"]
    labels = {e["name"]: e.get("label") or "" for e in roster["hands"] + roster["objects"]}
    return GfContext(
        hands=hands,
        objects=objects,
        present=set(prov.get("entities") or hands + objects),
        labels=labels,
        axes=axes,
        config=prov.get("engine_config") or {},
        segments=json.loads(ep.strings["gf.segments"][0]),
        plan=json.loads(ep.strings["gf.plan"][0]),
    )


def scene_graphs(ep: Episode) -> list[SceneGraph]:
    return [SceneGraph.from_json(s) for s in ep.strings["gf.scene_graph"]]


LEGEND_MAX_SERIES = 3  # what a legend lists in a curve pane without covering it; more: names on hover only


def present_hands(ctx: GfContext) -> list[int]:
    return [k for k, h in enumerate(ctx.hands) if h in ctx.present]


def present_objects(ctx: GfContext) -> list[int]:
    return [o for o, n in enumerate(ctx.objects) if n in ctx.present]


def entity_colors_of(
    hands: Sequence[str], objects: Sequence[str], labels: Mapping[str, str] | None = None
) -> dict[str, tuple[int, int, int]]:
    """Every entity's own colour: hands their hue (by rank among `hands`), objects their named colour (or their
    label's)."""
    labels = labels or {}
    out = {h: rgb(hand_color(h, rank)) for rank, h in enumerate(hands)}
    out.update({o: object_look(o, labels.get(o, "")).color for o in objects})
    return out


def entity_colors(ctx: GfContext) -> dict[str, tuple[int, int, int]]:
    """The colours of an episode's present entities."""
    return entity_colors_of(
        [ctx.hands[k] for k in present_hands(ctx)], [ctx.objects[o] for o in present_objects(ctx)], ctx.labels
    )


def info_series(ep: Episode, ctx: GfContext) -> list[Series]:
    """Entropies, MI, distances and distance entropy; columns of entities absent from the episode are left
    out. Hand-object curves take their hand's hue (one shade per object), as in `gfvla plot`."""
    h_count, o_count = len(ctx.hands), len(ctx.objects)
    hands, objects = present_hands(ctx), present_objects(ctx)
    keep_e = hands + [h_count + o for o in objects]
    colors = entity_colors(ctx)
    out = []
    ent = defined(ep.vectors["gf.entropy"]).reshape(ep.num_frames, h_count + o_count, len(ctx.axes))
    names = [(ctx.hands + ctx.objects)[i] for i in keep_e]
    out.append(
        scalar_series("curves/entropy", ent[:, keep_e].sum(axis=2), names, colors=[colors[n] for n in names])
    )
    ho = [(rank, k, o_rank, o) for rank, k in enumerate(hands) for o_rank, o in enumerate(objects)]
    ho_names = [f"{ctx.hands[k]} - {ctx.objects[o]}" for _, k, _, o in ho]
    ho_colors = [rgb(hand_object_color(ctx.hands[k], rank, o_rank)) for rank, k, o_rank, _ in ho]
    for key, path in (("gf.mi", "curves/ho_mi"), ("gf.ho_distance", "curves/ho_distance")):
        v = defined(ep.vectors[key]).reshape(ep.num_frames, h_count, o_count)
        out.append(
            scalar_series(
                path, np.stack([v[:, k, o] for _, k, _, o in ho], axis=1), ho_names, colors=ho_colors
            )
        )
    oo = [(a, b) for i, a in enumerate(objects) for b in objects[i + 1 :]]
    if oo:
        oo_names = [f"{ctx.objects[a]} - {ctx.objects[b]}" for a, b in oo]
        oo_colors = [rgb(pair_color(i)) for i in range(len(oo))]
        for key, path in (
            ("gf.oo_distance_entropy", "curves/oo_distance_entropy"),
            ("gf.oo_distance", "curves/oo_distance"),
        ):
            v = defined(ep.vectors[key]).reshape(ep.num_frames, o_count, o_count)
            out.append(
                scalar_series(path, np.stack([v[:, a, b] for a, b in oo], axis=1), oo_names, colors=oo_colors)
            )
    return out


NO_RELATION = "none"
FAMILIES = (
    ("HO", (COUPLED_MOTION, DOCKED), 0),
    ("OO", (E_OO, T_OO), 2),
)  # lane, its relations, gf.relation slot


def segmentation_series(ep: Episode, ctx: GfContext) -> list[Series]:
    """Per hand of the episode two lanes (its HO and its OO relation) of state changes, as in the paper's
    figure; a hand that never interacts keeps its lanes, empty. The relation colours are fixed (gfvla_data.palette)."""
    rel = ep.vectors["gf.relation"].reshape(ep.num_frames, len(ctx.hands), 4)
    out = []
    for k in present_hands(ctx):
        for family, codes, slot in FAMILIES:
            labels = [RELATION_LABELS[int(c)] if int(c) in codes else NO_RELATION for c in rel[:, k, slot]]
            rows = _change_rows(labels)
            values = [RELATION_LABELS[c] for c in codes]
            config = rr.StateConfiguration(
                values=values + [NO_RELATION],
                labels=values + [""],
                colors=[RELATION_RGB[c] for c in codes] + [rgb(NO_RELATION_COLOR)],
                visible=[True] * len(codes) + [False],
            )
            out.append(
                Series(
                    f"segmentation/{ctx.hands[k]}_{family}",
                    rr.StateChange,
                    rows,
                    {"state": [labels[i] for i in rows]},
                    static=[config],
                )
            )
    return out


def plan_series(ep: Episode, ctx: GfContext) -> Series:
    sub = ep.vectors["gf.subtask_index"]
    keys = [frozenset(int(v) for v in row if v >= 0) for row in sub]
    # The text also changes where "next" turns into the following subtask: at every subtask end.
    ends = {min(ep.num_frames - 1, int(s["end_frame"])) for s in ctx.segments.get("subtasks", [])}
    rows = np.array(sorted(set(_change_rows(keys).tolist()) | ends), dtype=np.int64)
    return Series(
        "plan",
        rr.TextDocument,
        rows,
        {
            "text": [plan_markdown(ctx.plan, ctx.segments, set(keys[i]), int(i)) for i in rows],
            "media_type": ["text/markdown"] * len(rows),
        },
    )


def _rotation(rpy):
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", rpy)


# 3D labels float above their entity, in dark text, so that they neither hide nor blend in; a hand's label
# floats higher than an object's, so that the two stay apart while the hand holds the object.
LABEL_LIFT_M = {"hand": 0.10, "object": 0.05}
LABEL_COLOR = (40, 40, 40)


def _label_series(
    rows: np.ndarray, path: str, text: str, centers: np.ndarray, lengths: np.ndarray, kind: str
) -> Series:
    lift = np.array([0.0, 0.0, LABEL_LIFT_M[kind]])
    return Series(
        path,
        rr.Points3D,
        rows,
        {"positions": centers + lift},
        lengths,
        [rr.Points3D.from_fields(labels=[text], radii=[0.001], colors=[LABEL_COLOR])],
    )


def world_series(
    graphs: list[SceneGraph], colors: dict[str, tuple[int, int, int]], rows: np.ndarray
) -> list[Series]:
    """Hands as spheres in their colour, blocks as their shapes and colours at their table poses, interactions
    as lines in the relation's colour (unlabelled: the graph view names them); nothing drawn while masked.
    `graphs[i]` is the graph of frame `rows[i]`; `colors` gives each entity's (`entity_colors`)."""
    out = []
    for node in graphs[0].nodes:
        poses = [next((n.pose for n in g.nodes if n.id == node.id and n.valid), None) for g in graphs]
        lengths = np.array([p is not None for p in poses], dtype=np.int64)
        valid = [p for p in poses if p is not None]
        centers = np.array([p[:3] for p in valid], dtype=np.float64).reshape(-1, 3)
        color = colors.get(node.id, rgb(UNKNOWN_OBJECT_COLOR))
        if node.kind == "hand":
            static = [
                rr.Ellipsoids3D.from_fields(
                    half_sizes=[[HAND_RADIUS_M] * 3], colors=[color], fill_mode="solid"
                )
            ]
            out.append(
                Series(
                    f"world/hands/{node.id}",
                    rr.Ellipsoids3D,
                    rows,
                    {"centers": centers},
                    lengths,
                    static,
                )
            )
            out.append(_label_series(rows, f"world/hands/{node.id}/label", node.id, centers, lengths, "hand"))
            continue
        look = object_look(node.id, node.label)
        path = f"world/objects/{node.id}"
        rot = [_rotation(p[3:]) for p in valid]
        if look.mesh is None:
            quats = np.array([r.as_quat() for r in rot], dtype=np.float64).reshape(-1, 4)  # x y z w, as rerun
            static = [rr.Boxes3D.from_fields(half_sizes=[look.half_size], colors=[color], fill_mode="solid")]
            out.append(
                Series(
                    path,
                    rr.Boxes3D,
                    rows,
                    {"centers": centers, "quaternions": quats},
                    lengths,
                    static,
                )
            )
        else:
            verts, tris = look.mesh
            world = np.concatenate([r.apply(verts) + c for r, c in zip(rot, centers)]).reshape(-1, 3)
            static = [rr.Mesh3D.from_fields(triangle_indices=tris, albedo_factor=color)]
            out.append(
                Series(path, rr.Mesh3D, rows, {"vertex_positions": world}, lengths * len(verts), static)
            )
        out.append(_label_series(rows, f"{path}/label", node.id, centers, lengths, "object"))
    strips, edge_colors, lengths = [], [], []
    for g in graphs:
        pos = {n.id: n.pose[:3] for n in g.nodes if n.valid}
        drawn = [e for e in g.edges if e.source in pos and e.target in pos]
        strips += [np.array([pos[e.source], pos[e.target]]) for e in drawn]
        edge_colors += [RELATION_RGB[RELATION_CODES[e.relation]] for e in drawn]
        lengths.append(len(drawn))
    out.append(
        Series(
            "world/relations",
            rr.LineStrips3D,
            rows,
            {"strips": strips, "colors": edge_colors},
            np.array(lengths, np.int64),
            [rr.LineStrips3D.from_fields(radii=[0.005])],
        )
    )
    return out


def relation_node_id(source: str, relation: str, target: str) -> str:
    return f"{source} -[{relation}]-> {target}"


# The graph view's layout, in its own units (about screen pixels at zoom 1): hands on a top row, objects on an
# arc below them, so that hand-object edges run down and object-object edges are chords that pass beside the
# nodes between them. Fixed per episode: nodes do not move while relations come and go.
GRAPH_HALF_WIDTH = 190.0
GRAPH_HAND_Y = -110.0
GRAPH_OBJECT_Y = 70.0
GRAPH_ARC_DROP = 60.0
GRAPH_BOUNDS = (
    (-GRAPH_HALF_WIDTH - 70.0, GRAPH_HALF_WIDTH + 70.0),
    (GRAPH_HAND_Y - 50.0, GRAPH_OBJECT_Y + GRAPH_ARC_DROP + 50.0),
)
NODE_RADIUS = 16.0
RELATION_NODE_RADIUS = 7.0
RELATION_OFFSET = 16.0  # a relation node sits beside its edge's midpoint, so that opposite edges stay apart


def graph_layout(hands: list[str], objects: list[str]) -> dict[str, tuple[float, float]]:
    def spread(n: int, half: float) -> np.ndarray:
        return np.zeros(1) if n == 1 else np.linspace(-half, half, n)

    pos = {h: (float(x), GRAPH_HAND_Y) for h, x in zip(hands, spread(len(hands), GRAPH_HALF_WIDTH * 0.6))}
    for name, x in zip(objects, spread(len(objects), GRAPH_HALF_WIDTH)):
        u = x / GRAPH_HALF_WIDTH
        pos[name] = (float(x), GRAPH_OBJECT_Y + GRAPH_ARC_DROP * (1.0 - u * u))
    return pos


def graph_series(
    graphs: list[SceneGraph], colors: dict[str, tuple[int, int, int]], rows: np.ndarray
) -> list[Series]:
    """GraphEdges carry no label or colour, so each edge goes through a small relation node that does:
    source -> (relation, coloured, with its MI) -> target. Nodes keep the places of `graph_layout`.
    `graphs[i]` is the graph of frame `rows[i]`."""
    node_ids = [n.id for n in graphs[0].nodes]
    kinds = {n.id: n.kind for n in graphs[0].nodes}
    layout = graph_layout(
        [n for n in node_ids if kinds[n] == "hand"], [n for n in node_ids if kinds[n] != "hand"]
    )
    ids, labels, node_colors, radii, positions, n_len = [], [], [], [], [], []
    edges, e_len = [], []
    for g in graphs:
        for n in g.nodes:
            ids.append(n.id)
            labels.append(n.id if n.valid else f"{n.id} (not seen)")
            node_colors.append(
                colors.get(n.id, rgb(UNKNOWN_OBJECT_COLOR)) if n.valid else rgb(NO_RELATION_COLOR)
            )
            radii.append(NODE_RADIUS)
            positions.append(layout.get(n.id, (0.0, 0.0)))
        for e in g.edges:
            code = RELATION_CODES[e.relation]
            node = relation_node_id(e.source, e.relation, e.target)
            (sx, sy), (tx, ty) = layout.get(e.source, (0.0, 0.0)), layout.get(e.target, (0.0, 0.0))
            dx, dy = tx - sx, ty - sy
            norm = float(np.hypot(dx, dy)) or 1.0
            ids.append(node)
            labels.append(RELATION_LABELS[code] + (f" (MI {e.mi:.2f})" if e.mi is not None else ""))
            node_colors.append(RELATION_RGB[code])
            radii.append(RELATION_NODE_RADIUS)
            positions.append(
                ((sx + tx) / 2 + RELATION_OFFSET * dy / norm, (sy + ty) / 2 - RELATION_OFFSET * dx / norm)
            )
            edges += [(e.source, node), (node, e.target)]
        n_len.append(len(g.nodes) + len(g.edges))
        e_len.append(2 * len(g.edges))
    nodes = Series(
        "graph",
        rr.GraphNodes,
        rows,
        {"node_ids": ids, "labels": labels, "colors": node_colors, "radii": radii, "positions": positions},
        np.array(n_len, np.int64),
        [rr.GraphNodes.from_fields(show_labels=True)],
    )
    links = Series(
        "graph",
        rr.GraphEdges,
        rows,
        {"edges": edges, "graph_type": ["directed"] * len(edges)},
        np.array(e_len, np.int64),
    )
    return [nodes, links]


def episode_series(ep: Episode) -> list[Series]:
    """Everything of an episode but its images, as columns."""
    out = vector_series(ep) + language_series(ep)
    if ep.has_gfvla():
        ctx = gf_context(ep)
        graphs = scene_graphs(ep)
        out += info_series(ep, ctx) + segmentation_series(ep, ctx) + [plan_series(ep, ctx)]
        colors, rows = entity_colors(ctx), _all_rows(ep)
        out += world_series(graphs, colors, rows) + graph_series(graphs, colors, rows)
    return out
