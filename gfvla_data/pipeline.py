"""One call from tracks to everything the engine derives: features, labels, graphs, segments, plan."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from gfvla_data.boundaries import refine_boundaries
from gfvla_data.config import EngineConfig
from gfvla_data.features import InfoFeatures, compute_features
from gfvla_data.graphs import FrameGraphs
from gfvla_data.interactions import FrameLabels, label_interactions
from gfvla_data.online import label_online
from gfvla_data.plan import Plan, make_plan
from gfvla_data.scene_graph import SceneGraph
from gfvla_data.segmentation import Segmentation, segment
from gfvla_data.tracks import Tracks


@dataclass
class Analysis:
    tracks: Tracks
    config: EngineConfig
    features: InfoFeatures
    labels: FrameLabels
    graphs: Sequence[SceneGraph]  # FrameGraphs: each frame's graph is built when first read
    segmentation: Segmentation
    plan: Plan


def analyze(tracks: Tracks, config: EngineConfig | None = None, instruction: str = "") -> Analysis:
    cfg = config or EngineConfig()
    cfg.validate()
    features = compute_features(tracks, cfg)
    if cfg.online:
        labels = label_online(tracks, cfg)
    else:
        labels = label_interactions(features, cfg)
    if cfg.refine_boundaries and cfg.window_mode == "centered" and not cfg.online:
        refine_boundaries(labels, tracks, features, cfg)
    graphs = FrameGraphs(tracks, labels, features)
    seg = segment(labels, tracks, cfg)
    plan = make_plan(tracks, features, seg, instruction, cfg.mi_threshold, cfg.oo_distance_m)
    return Analysis(
        tracks=tracks,
        config=cfg,
        features=features,
        labels=labels,
        graphs=graphs,
        segmentation=seg,
        plan=plan,
    )
