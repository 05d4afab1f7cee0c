"""Build the temporal scene graph (one `SceneGraph` per frame) from tracks and interaction labels.

`FrameGraphs` is the temporal graph as a sequence that builds each frame's `SceneGraph` when it is first read
(a graph is a dozen Python objects per frame, more than the whole numeric pipeline costs); `build_graphs`
returns them all as a list.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gfvla_data.features import InfoFeatures
from gfvla_data.interactions import NONE, RELATION_NAMES, FrameLabels
from gfvla_data.scene_graph import Edge, Node, SceneGraph
from gfvla_data.tracks import Entity, Tracks, make_tracks


class FrameGraphs(Sequence):
    """One `SceneGraph` per frame of `tracks`, built on first access and kept. Nodes: every entity with its 6D
    pose (None where masked). Edges: hand -> object for HO relations (with the window MI when `features` is
    given), manipulated object -> background object for OO relations."""

    def __init__(self, tracks: Tracks, labels: FrameLabels, features: InfoFeatures | None = None):
        self._tracks, self._labels, self._features = tracks, labels, features
        self._cache: list[SceneGraph | None] = [None] * tracks.num_frames
        self._pose: list | None = None

    def __len__(self) -> int:
        return len(self._cache)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} out of range (0..{len(self) - 1})")
        g = self._cache[index]
        if g is None:
            g = self._cache[index] = self._build(index)
        return g

    def _build(self, t: int) -> SceneGraph:
        tracks, labels, features = self._tracks, self._labels, self._features
        if self._pose is None:
            self._pose = np.concatenate([tracks.position, tracks.orientation], axis=2).tolist()  # (T, E, 6)
        return frame_graph(
            tracks.entities,
            int(tracks.frame_index[t]),
            float(tracks.timestamp[t]),
            self._pose[t],
            tracks.valid[t],
            labels.hands,
            labels.objects,
            labels.ho_relation[t],
            labels.ho_object[t],
            labels.oo_relation[t],
            labels.oo_object[t],
            features.ho_mi[t] if features is not None else None,
        )


def frame_graph(
    entities: Sequence[Entity],
    frame_index: int,
    timestamp: float,
    pose: Sequence[Sequence[float]],
    valid: np.ndarray,
    hands: Sequence[int],
    objects: Sequence[int],
    ho_relation: np.ndarray,
    ho_object: np.ndarray,
    oo_relation: np.ndarray,
    oo_object: np.ndarray,
    ho_mi: np.ndarray | None,
) -> SceneGraph:
    """One frame's `SceneGraph` from its poses (E x 6), validity and label rows (one entry per hand; object
    slots index `objects`); `ho_mi` (H, O) gives the HO edges their MI."""
    names = [e.name for e in entities]
    nodes = [
        Node(id=e.name, kind=e.kind, label=e.label, pose=tuple(pose[j]) if valid[j] else None)
        for j, e in enumerate(entities)
    ]
    edges: list[Edge] = []
    seen: set[tuple[str, str, str]] = set()
    for k, h in enumerate(hands):
        rel = int(ho_relation[k])
        if rel == NONE:
            continue
        slot = int(ho_object[k])
        obj = objects[slot]
        mi = float(ho_mi[k, slot]) if ho_mi is not None else None
        edges.append(Edge(names[h], names[obj], RELATION_NAMES[rel], mi))
        oo = int(oo_relation[k])
        if oo != NONE:
            other = objects[int(oo_object[k])]
            key = (names[obj], names[other], RELATION_NAMES[oo])
            if key not in seen:  # both hands can hold the same pair
                seen.add(key)
                edges.append(Edge(*key, None))
    return SceneGraph(frame_index=frame_index, timestamp=timestamp, nodes=nodes, edges=edges)


def build_graphs(
    tracks: Tracks, labels: FrameLabels, features: InfoFeatures | None = None
) -> list[SceneGraph]:
    """Every frame's scene graph (see `FrameGraphs`), as a list."""
    return list(FrameGraphs(tracks, labels, features))


def tracks_from_graphs(graphs: Sequence[SceneGraph], fps: float, source: str = "<graphs>") -> Tracks:
    """The tracks a sequence of scene graphs carries in its nodes (entities of the first graph; a node without
    a pose is masked): what a converted dataset's stored graphs let the engine be re-run on."""
    if not graphs:
        raise ValueError("tracks_from_graphs: no graphs")
    entities = [Entity(n.id, n.kind, n.label) for n in graphs[0].nodes]
    pose = np.full((len(graphs), len(entities), 6), np.nan)
    index = {e.name: j for j, e in enumerate(entities)}
    for t, g in enumerate(graphs):
        for n in g.nodes:
            if n.pose is not None and n.id in index:
                pose[t, index[n.id]] = n.pose
    valid = np.all(np.isfinite(pose), axis=2)
    tracks = make_tracks(
        entities, pose[:, :, :3], fps, orientation=pose[:, :, 3:], valid=valid, source=source
    )
    tracks.frame_index = np.array([g.frame_index for g in graphs], dtype=np.int64)
    tracks.timestamp = np.array([g.timestamp for g in graphs], dtype=np.float64)
    return tracks
