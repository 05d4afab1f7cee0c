"""The env's `scene_graph` observation: the engine's scene graph of what the env observes, computed causally.

A policy trained on a converted dataset reads `observation.scene_graph`, the flat `GraphEncoding` vector over
the dataset's entity roster (hands first, then objects; length 8N + 4N^2). In the env the same vector is
computed from the simulator's poses of the two grippers (the hands of robot trials: their TCPs, as `ee_pose`
records them) and the blocks (as `/objects/<id>/pose` records them), sampled at `sample_hz` (30 Hz, the
trials' object-pose rate) inside the physics loop, never at the 5 Hz control rate: the engine's 1 s window
then holds 30 samples, as in the dataset.

Online: every sample goes into the engine's stream (`gfvla_data.online.OnlineEngine`, the dataset's settings
as `online_config` turns them online, lookahead 0) and the vector is the graph of the latest sample, decided
from the samples up to it: what a dataset converted with `recipes/engine_online.yaml` holds for that frame. The
stream keeps a constant amount of state, so a step costs the same at the end of an episode as at its start.
A dataset converted with the paper's state machine on trailing windows (`window_mode: causal` without
`online`, `recipes/engine_causal_window.yaml`) gets that machine instead, run over the samples observed so far
(its state machine needs the history; a few ms per step for single-block tasks), so that a policy trained on it
sees what it was trained on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gfvla_data.config import EngineConfig
from gfvla_data.errors import GfvlaError
from gfvla_data.features import compute_features
from gfvla_data.graphs import build_graphs
from gfvla_data.interactions import label_interactions
from gfvla_data.online import OnlineEngine, online_config
from gfvla_data.scene_graph import SceneGraph, encode_graph, make_encoding
from gfvla_data.tracks import Entity, make_tracks
from lerobot_env_gfvla.scene import ARMS

SAMPLE_HZ = 30.0


@dataclass(frozen=True)
class GraphRoster:
    """The training dataset's entity order and encoding capacity."""

    hands: tuple[str, ...]  # each names its arm ("left" / "right" in the name), e.g. left_gripper
    objects: tuple[str, ...]
    max_entities: int

    @property
    def names(self) -> tuple[str, ...]:
        return self.hands + self.objects

    @property
    def size(self) -> int:
        return 8 * self.max_entities + 4 * self.max_entities**2

    @classmethod
    def of_grippers_and(cls, blocks: Sequence[str]) -> GraphRoster:
        """The env's two grippers and `blocks`: the roster of a graph that no training dataset fixes."""
        hands = tuple(f"{arm}_gripper" for arm in ARMS)
        return cls(hands, tuple(blocks), len(hands) + len(blocks))


def hand_arm(name: str) -> str:
    for arm in ("left", "right"):
        if arm in name.lower():
            return arm
    raise GfvlaError(
        f"roster hand {name!r} names no arm; the env's hands are its grippers, so a hand must have "
        "'left' or 'right' in its name (as the topic map's left_gripper / right_gripper do)"
    )


def causal_config(config: EngineConfig) -> EngineConfig:
    """The dataset's engine settings as the env runs them while acting: the online engine (lookahead 0), or,
    for a dataset made with the windowed causal machine, that machine without the rules that look ahead."""
    if config.window_mode == "causal" and not config.online:
        return dataclasses.replace(config, confirm_eoo_by_release=False, refine_boundaries=False)
    return online_config(config, lookahead_frames=0)


def _last_frame(obj, count: int):
    changes = {
        f.name: getattr(obj, f.name)[-1:]
        for f in dataclasses.fields(obj)
        if isinstance(getattr(obj, f.name), np.ndarray)
        and getattr(obj, f.name).ndim >= 1
        and getattr(obj, f.name).shape[0] == count
    }
    return dataclasses.replace(obj, **changes)


@dataclass
class SceneGraphObserver:
    """Samples poses during physics and encodes the latest causal scene graph."""

    roster: GraphRoster
    config: EngineConfig
    block_ids: list[str]
    sample_hz: float = SAMPLE_HZ
    _arms: list[str] = field(default_factory=list)
    _objects: list[str] = field(default_factory=list)
    _count: int = 0
    _rows: list[np.ndarray] = field(default_factory=list)
    _next_t: float = 0.0
    _t0: float = 0.0

    def __post_init__(self) -> None:
        extra = [b for b in self.block_ids if b not in self.roster.objects]
        if extra:
            raise GfvlaError(
                f"scene graph: the env's blocks {extra} are not in the training dataset's roster "
                f"{list(self.roster.objects)}; evaluate on the task the dataset was converted from"
            )
        self._arms = [hand_arm(h) for h in self.roster.hands]
        self._objects = [o for o in self.roster.objects if o in self.block_ids]  # absent ones stay padded
        self.config = causal_config(self.config)
        self._encoding = make_encoding(self.roster.names, self.roster.max_entities)
        self._entities = tuple(
            [Entity(h, "hand", "gripper") for h in self.roster.hands]
            + [Entity(o, "object", o) for o in self._objects]
        )

    def reset(self, world) -> None:
        self._engine = (
            OnlineEngine(self._entities, self.sample_hz, self.config) if self.config.online else None
        )
        self._latest = None
        self._rows = []
        self._count = 0
        self._t0 = world.time
        self._next_t = 0.0
        self.sample(world)

    @property
    def samples(self) -> int:
        """Samples taken since the reset (the reset's own included)."""
        return self._count

    def sample(self, world) -> None:
        """Take the poses when the next sample instant has come (call after each physics step)."""
        t = world.time - self._t0
        if t + 1e-9 < self._next_t:
            return
        row = [np.r_[world.tcp_pose(a).pos, world.tcp_pose(a).rpy] for a in self._arms]
        row += [np.r_[world.block_pose(b).pos, world.block_pose(b).rpy] for b in self._objects]
        pose = np.asarray(row, dtype=np.float64)
        if self._engine is not None:
            self._latest = self._engine.push(pose[:, :3], pose[:, 3:])
        else:
            self._rows.append(pose)
        self._count += 1
        self._next_t = self._count / self.sample_hz

    def latest_graph(self) -> SceneGraph:
        """The scene graph of the latest sample, decided from the samples up to it (its frame index is the
        sample's, its timestamp seconds since the reset)."""
        if self._engine is not None:
            return self._engine.graph(self._latest)
        pose = np.stack(self._rows)  # (T, E, 6): the windowed machine reruns over the history
        tracks = make_tracks(self._entities, pose[:, :, :3], self.sample_hz, orientation=pose[:, :, 3:])
        features = compute_features(tracks, self.config)
        labels = label_interactions(features, self.config)
        n = tracks.num_frames
        return build_graphs(_last_frame(tracks, n), _last_frame(labels, n), _last_frame(features, n))[0]

    def encode(self) -> np.ndarray:
        """The GraphEncoding vector of the latest sample, decided from the samples up to it."""
        return encode_graph(self.latest_graph(), self._encoding)
