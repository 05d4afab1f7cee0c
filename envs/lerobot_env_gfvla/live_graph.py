"""A live view of the env's episodes: every 30 Hz sample's online scene graph, every env step's action and grasp /
place events, and the policy's generated plan, handed to a sink while the episode runs (`gfvla sim eval-policy
--view`, whose sink is the rerun recording of `gfvla_viewer.live`).

The graph shown is the one the policy observes wherever the env computes its `scene_graph` observation with the
online engine (`--dataset-root` of a dataset converted with the offline or online engine): the env's own
`SceneGraphObserver`, sample for sample. Where the env has no graph observation (a policy that reads none) or runs
the windowed causal machine for it (a dataset converted with `engine_causal_window.yaml`, whose graph the env
builds once per env step), the watcher runs its own online stream over the two grippers and the task's blocks
with the engine's defaults (`online_config`, lookahead 0), and `LiveEpisode.graph_source` says which.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gfvla_data.config import EngineConfig
from gfvla_data.scene_graph import SceneGraph
from lerobot_env_gfvla.scene_graph_obs import GraphRoster, SceneGraphObserver

POLICY_GRAPH = "the policy's observation.scene_graph (the env's online engine)"
VIEW_GRAPH = "the online engine, defaults, lookahead 0 (the policy does not read this graph)"


@dataclass(frozen=True)
class LiveEpisode:
    """What a new episode's view needs before its first sample."""

    task: str
    seed: int
    instruction: str
    hands: tuple[str, ...]
    objects: tuple[str, ...]
    graph_source: str  # POLICY_GRAPH or VIEW_GRAPH


class LiveSink(Protocol):
    def begin(self, episode: LiveEpisode) -> None:
        """A new episode starts (called before its first sample)."""

    def graph(self, sample: int, t: float, graph: SceneGraph) -> None:
        """Sample `sample` (0 at the reset, `t` seconds after it) and its graph, decided from the samples up to it."""

    def step(self, step: int, t: float, action: np.ndarray, events: Sequence[dict], success: bool) -> None:
        """Env step `step` (1 after the first) ended at `t`: its 14-D command, the events decided since."""

    def plan(self, text: str) -> None:
        """The plan the policy generated for this episode."""

    def end(self, summary: dict) -> None:
        """The episode ended (`GfvlaBlocksEnv.episode_summary()`)."""


class LiveGraphWatcher:
    """An env watcher (`GfvlaBlocksEnv.watchers`) that feeds a `LiveSink`. An episode's view begins at its first
    physics step, so that the reset a vector env makes within the step that ends an episode (and that the next
    rollout resets again) shows no empty episode."""

    def __init__(self, sink: LiveSink, plan_source: Callable[[], Sequence[str]] | None = None):
        self.sink = sink
        self.plan_source = plan_source  # the policy's latest generated plans (GF-VLA: last_generated_plans)
        self._observer: SceneGraphObserver | None = None
        self._own = False
        self._pending: LiveEpisode | None = None
        self._reset_graph: SceneGraph | None = None
        self._open = False
        self._seen = 0
        self._events = 0
        self._plan: str | None = None

    def on_reset(self, env) -> None:
        if self._open:
            self.sink.end(env.last_episode or {})
            self._open = False
        env_observer = env.graph_observer
        self._own = env_observer is None or not env_observer.config.online
        if self._own:
            blocks = list(env.world.block_ids)
            # the engine's defaults, which the observer runs online at lookahead 0
            self._observer = SceneGraphObserver(GraphRoster.of_grippers_and(blocks), EngineConfig(), blocks)
            self._observer.reset(env.world)
        else:
            self._observer = env_observer
        roster = self._observer.roster
        self._pending = LiveEpisode(
            env.task,
            int(env.layout.seed),
            env.task_description,
            roster.hands,
            tuple(o for o in roster.objects if o in env.world.block_ids),
            VIEW_GRAPH if self._own else POLICY_GRAPH,
        )
        self._reset_graph = self._observer.latest_graph()  # sample 0, taken at the reset
        self._seen, self._events, self._plan = 0, 0, None

    def on_substep(self, env) -> None:
        if self._observer is None:
            return
        if self._own:
            self._observer.sample(env.world)
        if self._pending is not None:  # the episode's first physics step: its view begins
            self.sink.begin(self._pending)
            self.sink.graph(0, 0.0, self._reset_graph)
            self._pending, self._reset_graph, self._open, self._seen = None, None, True, 1
        if self._observer.samples > self._seen:
            k = self._observer.samples - 1
            self.sink.graph(k, k / self._observer.sample_hz, self._observer.latest_graph())
            self._seen = self._observer.samples

    def on_step(self, env, action: np.ndarray, info: dict) -> None:
        if not self._open:
            return
        events = info.get("events") or []
        start = self._events  # events are shown once decided (a grasp holds or not, a place is good or not)
        while self._events < len(events) and events[self._events].get("success") is not None:
            self._events += 1
        new = events[start : self._events]
        self.sink.step(
            env.steps, env.steps * env.control_dt, np.asarray(action), new, bool(info.get("is_success"))
        )
        if self.plan_source is not None:
            plans = list(self.plan_source() or [])
            if plans and plans[0] != self._plan:
                self._plan = plans[0]
                self.sink.plan(self._plan)

    def finish(self, env) -> None:
        """The last episode's end (call after the last rollout)."""
        if self._open:
            self.sink.end(env.episode_summary() if env.steps > 0 else (env.last_episode or {}))
            self._open = False
