"""gfvla_data: the information-theoretic scene-graph engine of gfvla.

Data flows one way: recording -> `Tracks` -> `InfoFeatures` -> `FrameLabels` (interactions) -> `SceneGraph`s
-> `Segmentation` -> plan -> dataset. Each stage is a module with one job; I/O lives only at the edges
(`tracks.read_tracks`, `scene_graph.write_graphs_jsonl`, the CLI).
"""

__version__ = "0.1.0"
