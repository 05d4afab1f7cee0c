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
from gfvla_data.tracks import Tracks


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
        names = tracks.names
        pose, valid = self._pose[t], tracks.valid[t]
        nodes = [
            Node(id=e.name, kind=e.kind, label=e.label, pose=tuple(pose[j]) if valid[j] else None)
            for j, e in enumerate(tracks.entities)
        ]
        edges: list[Edge] = []
        seen: set[tuple[str, str, str]] = set()
        for k, h in enumerate(labels.hands):
            rel = int(labels.ho_relation[t, k])
            if rel == NONE:
                continue
            slot = int(labels.ho_object[t, k])
            obj = labels.objects[slot]
            mi = float(features.ho_mi[t, k, slot]) if features is not None else None
            edges.append(Edge(names[h], names[obj], RELATION_NAMES[rel], mi))
            oo = int(labels.oo_relation[t, k])
            if oo != NONE:
                other = labels.objects[int(labels.oo_object[t, k])]
                key = (names[obj], names[other], RELATION_NAMES[oo])
                if key not in seen:  # both hands can hold the same pair
                    seen.add(key)
                    edges.append(Edge(*key, None))
        return SceneGraph(
            frame_index=int(tracks.frame_index[t]),
            timestamp=float(tracks.timestamp[t]),
            nodes=nodes,
            edges=edges,
        )


def build_graphs(
    tracks: Tracks, labels: FrameLabels, features: InfoFeatures | None = None
) -> list[SceneGraph]:
    """Every frame's scene graph (see `FrameGraphs`), as a list."""
    return list(FrameGraphs(tracks, labels, features))
