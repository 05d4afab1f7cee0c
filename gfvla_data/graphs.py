"""Build the temporal scene graph (one `SceneGraph` per frame) from tracks and interaction labels."""

from __future__ import annotations

import numpy as np

from gfvla_data.features import InfoFeatures
from gfvla_data.interactions import NONE, RELATION_NAMES, FrameLabels
from gfvla_data.scene_graph import Edge, Node, SceneGraph
from gfvla_data.tracks import Tracks


def build_graphs(tracks: Tracks, labels: FrameLabels, features: InfoFeatures | None = None) -> list[SceneGraph]:
    """Nodes: every entity with its 6D pose (None where masked). Edges: hand -> object for HO relations (with the
    window MI when `features` is given), manipulated object -> background object for OO relations."""
    names = tracks.names
    ents = tracks.entities
    pose = np.concatenate([tracks.position, tracks.orientation], axis=2)  # (T, E, 6)
    graphs = []
    for t in range(tracks.num_frames):
        nodes = [
            Node(id=e.name, kind=e.kind, label=e.label,
                 pose=tuple(float(v) for v in pose[t, j]) if tracks.valid[t, j] else None)
            for j, e in enumerate(ents)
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
        graphs.append(SceneGraph(frame_index=int(tracks.frame_index[t]), timestamp=float(tracks.timestamp[t]),
                                 nodes=nodes, edges=edges))
    return graphs
