"""The live view of the env's episodes (`gfvla sim eval-policy --view`): the watcher hands the sink every 30 Hz
sample's graph, the one the policy observes where the env computes one online (sample for sample), or its own
online stream where the policy reads no graph; grasps and places once decided; one view per episode that
stepped (the vector env's autoreset makes none); and the rerun recordings it writes read back with the world, the
graph, the commands and the events of every episode."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import one_line_error

from gfvla_data.errors import GfvlaError
from gfvla_data.scene_graph import encode_graph

pytestmark = pytest.mark.timeout(300)
TASK = "single_hand_move"


class ListSink:
    def __init__(self):
        self.episodes, self.graphs, self.steps, self.plans, self.ends = [], [], [], [], []

    def begin(self, episode):
        self.episodes.append(episode)

    def graph(self, sample, t, graph):
        self.graphs.append((len(self.episodes), sample, t, graph))

    def step(self, step, t, action, events, success):
        self.steps.append((len(self.episodes), step, t, np.array(action), list(events), success))

    def plan(self, text):
        self.plans.append(text)

    def end(self, summary):
        self.ends.append(summary)


def _env(scene_graph: bool):
    import lerobot  # noqa: F401  (the EnvConfig registers with LeRobot loaded)

    from lerobot_env_gfvla.configuration import GfvlaBlocksEnvConfig
    from lerobot_env_gfvla.env import GfvlaBlocksEnv

    cfg = GfvlaBlocksEnvConfig(task=TASK, scene_graph=scene_graph, obs_type="agent_pos")
    return GfvlaBlocksEnv(**{k: v for k, v in cfg.gym_kwargs.items() if k != "max_episode_steps"})


def _expert_episode(env, watcher, seed: int, max_steps: int = 120):
    """Reset and run the scripted expert until success; returns the observations' graph vectors."""
    from lerobot_env_gfvla.expert import ScriptedExpert

    if watcher not in env.watchers:
        env.watchers.append(watcher)
    obs, _ = env.reset(seed=seed)
    expert = ScriptedExpert(env)
    expert.reset()
    vectors = [obs.get("scene_graph")]
    for _ in range(max_steps):
        obs, _, terminated, _, _ = env.step(expert.act())
        vectors.append(obs.get("scene_graph"))
        if terminated:
            break
    return vectors


def test_the_view_shows_the_graph_the_policy_observes_sample_for_sample():
    from lerobot_env_gfvla.live_graph import POLICY_GRAPH, LiveGraphWatcher

    env = _env(scene_graph=True)
    sink = ListSink()
    watcher = LiveGraphWatcher(sink, plan_source=lambda: ["PickObjDual ..."])
    vectors = _expert_episode(env, watcher, seed=3)
    steps = len(vectors) - 1
    assert sink.episodes[0].graph_source == POLICY_GRAPH and sink.episodes[0].seed == 3
    samples = [s for _, s, _, _ in sink.graphs]
    assert samples == list(range(len(samples))) and len(samples) == 1 + 6 * steps  # 30 Hz at 5 Hz steps
    times = np.array([t for _, _, t, _ in sink.graphs])
    np.testing.assert_allclose(np.diff(times), 1 / 30)
    # every env step's observation is the graph of its last sample, as the view showed it
    enc = env.graph_observer._encoding
    for k in range(steps + 1):
        np.testing.assert_array_equal(encode_graph(sink.graphs[6 * k][3], enc), vectors[k])
    edges = [len(g.edges) for _, _, _, g in sink.graphs]
    assert edges[0] == 0 and max(edges) > 0  # the grasp's edge appears while the expert carries the block
    # grasps and places shown once decided, each once, in order
    events = [e for *_, ev, _ in sink.steps for e in ev]
    assert [e["kind"] for e in events] == ["grasp", "place"] and all(e["success"] for e in events)
    assert sink.steps[-1][-1] is True and sink.plans == ["PickObjDual ..."]
    watcher.finish(env)
    assert sink.ends[0]["success"] and sink.ends[0]["steps"] == steps
    env.close()


def test_without_a_graph_observation_the_view_runs_its_own_online_stream():
    from lerobot_env_gfvla.live_graph import VIEW_GRAPH, LiveGraphWatcher

    env = _env(scene_graph=False)
    assert env.graph_observer is None
    sink = ListSink()
    watcher = LiveGraphWatcher(sink)
    _expert_episode(env, watcher, seed=3, max_steps=40)
    env.reset(seed=4)  # an autoreset that is reset again before any step: no view of its own
    _expert_episode(env, watcher, seed=5, max_steps=3)
    watcher.finish(env)
    assert [e.seed for e in sink.episodes] == [3, 5] and len(sink.ends) == 2
    assert all(e.graph_source == VIEW_GRAPH for e in sink.episodes)
    assert [n.id for n in sink.graphs[0][3].nodes][:2] == ["left_gripper", "right_gripper"]
    assert max(len(g.edges) for k, _, _, g in sink.graphs if k == 1) > 0
    assert sink.ends[0]["steps"] == 40 and sink.ends[1]["steps"] == 3
    env.close()


def test_rerun_recordings_hold_every_episode(tmp_path):
    from rerun.experimental import RrdReader

    from gfvla_viewer.live import LiveRecordings, RerunLiveSink
    from lerobot_env_gfvla.live_graph import LiveGraphWatcher

    out = tmp_path / "live.rrd"
    recordings = LiveRecordings(str(out), application_id="gfvla live test")
    watcher = LiveGraphWatcher(RerunLiveSink(recordings, "expert"), plan_source=lambda: ["a plan"])
    env = _env(scene_graph=True)
    _expert_episode(env, watcher, seed=3)
    _expert_episode(env, watcher, seed=4, max_steps=5)
    watcher.finish(env)
    env.close()
    assert not out.exists()  # written when the run ends, not before
    assert recordings.close() == out and out.is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["live.rrd"]  # no scratch left
    reader = RrdReader(out)
    stores = reader.recordings()
    assert len(stores) == 2 and len(reader.blueprints()) == 2
    for store, steps in zip(stores, (None, 5)):
        rows: dict[str, int] = {}
        texts = []
        for ch in reader.stream(store=store):
            batch = ch.to_record_batch()
            rows[ch.entity_path.lstrip("/")] = rows.get(ch.entity_path.lstrip("/"), 0) + batch.num_rows
            if ch.entity_path == "/events":
                texts += [v for k, v in batch.to_pydict().items() if k.endswith("TextLog:text")]
        assert {"graph", "world/relations", "world/hands/left_gripper", "world/objects/red_cube"} <= set(rows)
        assert {"plan", "episode", "action/left/x"} <= set(rows)
        if steps == 5:
            assert rows["action/left/x"] == 5 + 1  # five commands and the series' static style
        else:
            assert any("grasp" in str(t) for t in texts) and any("place" in str(t) for t in texts)


def test_a_view_target_that_cannot_be_written_is_one_line(tmp_path):
    from gfvla_viewer.live import LiveRecordings

    one_line_error(GfvlaError, lambda: LiveRecordings(str(tmp_path / "x.txt"), "a"), ".rrd")
    one_line_error(GfvlaError, lambda: LiveRecordings(str(tmp_path / "no" / "x.rrd"), "a"), "does not exist")
    (tmp_path / "old.rrd").write_bytes(b"kept")
    one_line_error(GfvlaError, lambda: LiveRecordings(str(tmp_path / "old.rrd"), "a"), "exists")
    assert (tmp_path / "old.rrd").read_bytes() == b"kept"
    empty = LiveRecordings(str(tmp_path / "none.rrd"), "a")
    one_line_error(GfvlaError, empty.close, "no episode ran")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.rrd"]
