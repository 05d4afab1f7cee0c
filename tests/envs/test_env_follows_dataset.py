"""The env and a dataset converted the documented way (`gfvla convert trials ... --fps 5`) share one time base
and one observation layout: the env's step lasts one dataset frame, the dataset's actions replayed open-loop
through the env reach the expert's success, `--env.dataset_root` gives the env the dataset's features (scene
graph included, computed causally), and a dataset the env cannot serve is a one-line error naming both sides."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, one_line_error

from gfvla_data.errors import GfvlaError
from gfvla_data.scene_graph import encode_graph

pytestmark = [pytest.mark.timeout(900), pytest.mark.slow]
TASK = "single_hand_move"


def readme_block(*starts: str) -> list[str]:
    """The README's shell commands that start with `starts`, continuation lines joined."""
    text = (REPO / "README.md").read_text()
    lines = re.sub(r"\\\n\s*", " ", text).splitlines()
    return [next(ln.strip() for ln in lines if ln.strip().startswith(s)) for s in starts]


@pytest.fixture(scope="module")
def trials(tmp_path_factory) -> Path:
    """One expert trial recorded at 64x48."""
    from lerobot_env_gfvla.record_trials import record_trials

    out = tmp_path_factory.mktemp("timebase") / "trials"
    res = record_trials(TASK, 1, out, seed=3, width=64, height=48, progress=False)
    assert res[0]["success"]
    return out


def convert_as_documented(trials: Path, out: Path, topic_map: str = "gfvla_sim_trials.yaml") -> Path:
    """The README's `gfvla convert trials` line, pointed at these trials (and optionally another topic map)."""
    from gfvla_cli.main import main

    (line,) = readme_block("$G convert trials")
    args = line.split()[1:]  # drop "$G"
    args = [
        a.replace("trials/", str(trials))
        .replace("data/letter_L_trials", str(out))
        .replace("recipes/gfvla_sim_trials.yaml", str(REPO / "recipes" / topic_map))
        for a in args
    ]
    assert "--fps" in args and args[args.index("--fps") + 1] == "5"  # the documented training path
    assert main(args + ["--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def trial_dataset(trials) -> Path:
    """The trial converted with the README's line: two cameras, 5 fps."""
    return convert_as_documented(trials, trials.parent / "data")


@pytest.fixture(scope="module")
def state_dataset(trials) -> Path:
    """The same trial converted without its cameras (state, block poses, scene graph): cheap policies."""
    return convert_as_documented(trials, trials.parent / "data_state", "gfvla_sim_trials_no_cameras.yaml")


def dataset_frames(root: Path):
    import pyarrow.parquet as pq

    t = pq.read_table(sorted((root / "data").rglob("*.parquet"))[0]).to_pandas()
    return t[t.episode_index == 0]


def env_for(root: Path, task: str = TASK):
    import lerobot  # noqa: F401  (the EnvConfig registers with LeRobot loaded)

    from lerobot_env_gfvla.configuration import GfvlaBlocksEnvConfig
    from lerobot_env_gfvla.env import GfvlaBlocksEnv

    cfg = GfvlaBlocksEnvConfig(task=task, dataset_root=str(root))
    kw = {k: v for k, v in cfg.gym_kwargs.items() if k != "max_episode_steps"}
    return cfg, GfvlaBlocksEnv(**kw)


def test_env_step_is_one_dataset_frame(trial_dataset):
    from lerobot_env_gfvla.env import CONTROL_HZ, GfvlaBlocksEnv

    info = json.loads((trial_dataset / "meta" / "info.json").read_text())
    env = GfvlaBlocksEnv(TASK, obs_type="agent_pos")
    assert info["fps"] == CONTROL_HZ
    assert env.substeps * env.world.dt == pytest.approx(1.0 / info["fps"], abs=1e-12)  # physics per step
    assert env.metadata["render_fps"] == info["fps"]
    f = dataset_frames(trial_dataset)
    np.testing.assert_allclose(f["timestamp"].to_numpy(), np.arange(len(f)) / info["fps"], atol=1e-6)
    env.close()


def test_open_loop_replay_reaches_the_experts_success(trial_dataset):
    f = dataset_frames(trial_dataset)
    meta = json.loads(f["gf.provenance"].iloc[0])["metadata"]
    assert meta["success"] is True and meta["time_base"]["dataset_fps"] == 5.0
    actions = np.stack(f["action"].to_numpy())
    states = np.stack(f["observation.state"].to_numpy())
    _, env = env_for(trial_dataset)
    obs, _ = env.reset(seed=meta["seed"])
    err = [np.abs(obs["agent_pos"][:6] - states[0, :6]).max()]
    success = False
    for k, a in enumerate(actions):
        obs, _, terminated, _, info = env.step(a)
        if k + 1 < len(states):  # the state after step k is frame k+1's state: the same instant
            err.append(np.abs(obs["agent_pos"][:6] - states[k + 1, :6]).max())
        if terminated:
            success = info["is_success"]
            break
    env.close()
    assert success, f"replay ended after {k + 1} of {len(actions)} steps without success"
    assert np.median(err) < 0.005  # metres / radians: the env's pose at each step is the recorded one


def test_env_observations_follow_the_dataset(trial_dataset):
    from lerobot.envs.utils import env_to_policy_features

    info = json.loads((trial_dataset / "meta" / "info.json").read_text())["features"]
    cfg, env = env_for(trial_dataset)
    env_feats = env_to_policy_features(cfg)
    obs_keys = sorted(k for k in info if k.startswith("observation."))
    assert sorted(k for k in env_feats if k.startswith("observation.")) == obs_keys
    for k in obs_keys:
        want = tuple(info[k]["shape"])
        want = (want[2], want[0], want[1]) if info[k]["dtype"] == "video" else want
        assert tuple(env_feats[k].shape) == want, k
    obs, _ = env.reset(seed=3)
    assert set(obs["pixels"]) == {"top", "oblique"} and obs["pixels"]["top"].shape == (48, 64, 3)
    f = dataset_frames(trial_dataset)
    g0 = np.stack(f["observation.scene_graph"].to_numpy())[0]
    assert obs["scene_graph"].shape == g0.shape
    np.testing.assert_allclose(obs["scene_graph"], g0, atol=1e-3)  # the first frame: same poses, no edges yet
    np.testing.assert_allclose(
        obs["environment_state"], np.stack(f["observation.environment_state"].to_numpy())[0], atol=1e-5
    )
    env.close()


def replay_graphs(dataset: Path):
    """Replay a converted trial's actions in the env that follows the dataset: (env, N, the dataset's scene
    graphs, the env's scene graph after reset and after each step)."""
    f = dataset_frames(dataset)
    seed = json.loads(f["gf.provenance"].iloc[0])["metadata"]["seed"]
    actions = np.stack(f["action"].to_numpy())
    ds_graph = np.stack(f["observation.scene_graph"].to_numpy())
    _, env = env_for(dataset)
    obs, _ = env.reset(seed=seed)
    env_graph = [obs["scene_graph"]]
    for a in actions[:-1]:
        obs, _, terminated, _, _ = env.step(a)
        env_graph.append(obs["scene_graph"])
        if terminated:
            break
    return env, env.graph_observer.roster.max_entities, ds_graph, env_graph


def test_env_scene_graph_is_causal_and_gains_the_grasp_edge(trial_dataset, monkeypatch):
    """Replaying the trial, the env's graph gets the gripper->block edge the dataset has, a little later
    (online engine), and a graph once emitted is the one a stream of the samples up to it alone gives."""
    from gfvla_data.online import OnlineEngine

    samples = []
    push = OnlineEngine.push

    def recording(self, position, orientation=None, *args, **kwargs):
        samples.append((np.array(position), np.array(orientation)))
        return push(self, position, orientation, *args, **kwargs)

    monkeypatch.setattr(OnlineEngine, "push", recording)
    env, n, ds_graph, env_graph = replay_graphs(trial_dataset)
    env_edges = np.array([g[8 * n :].sum() for g in env_graph])
    ds_edges = ds_graph[: len(env_edges), 8 * n :].sum(axis=1)
    first_env, first_ds = int(np.argmax(env_edges > 0)), int(np.argmax(ds_edges > 0))
    assert env_edges.any() and ds_edges.any()
    assert first_ds <= first_env <= first_ds + 6  # within ~1 s (5 Hz frames) of the offline graph
    # causality: a fresh stream of the 30 Hz samples up to step k (sample 0 at reset) gives step k's graph
    observer = env.graph_observer
    k = first_env
    fresh = OnlineEngine(observer._entities, observer.sample_hz, observer.config)
    for position, orientation in samples[: 1 + 6 * k]:
        frame = push(fresh, position, orientation)
    np.testing.assert_array_equal(encode_graph(fresh.graph(frame), observer._encoding), env_graph[k])
    env.close()


def test_dataset_the_env_cannot_serve_is_one_line(trial_dataset, tmp_path):
    from lerobot_env_gfvla.configuration import GfvlaBlocksEnvConfig

    one_line_error(
        GfvlaError,
        lambda: GfvlaBlocksEnvConfig(task="letter_L", dataset_root=str(trial_dataset)),
        "lack the env's blocks",
        "letter_L",
        str(trial_dataset),
    )
    one_line_error(
        GfvlaError,
        lambda: GfvlaBlocksEnvConfig(task=TASK, dataset_root=str(tmp_path)),
        "meta/info.json",
        "--env.dataset_root",
    )
    fake = tmp_path / "depth"
    (fake / "meta").mkdir(parents=True)
    info = json.loads((trial_dataset / "meta" / "info.json").read_text())
    info["features"]["observation.images.top_depth"] = dict(
        info["features"]["observation.images.top"], shape=[48, 64, 1]
    )
    del info["features"]["observation.scene_graph"]  # no data files here to read the roster from
    (fake / "meta" / "info.json").write_text(json.dumps(info))
    one_line_error(
        GfvlaError,
        lambda: GfvlaBlocksEnvConfig(task=TASK, dataset_root=str(fake)),
        "observation.images.top_depth",
        "env gfvla_blocks",
    )


# ---- a policy trained on the dataset, evaluated the documented ways
# ------------------------------------------------------------------------------------------------------------


def _exe(name: str) -> str:
    import sys

    return str(Path(sys.executable).with_name(name))


def _run(cmd: list[str], cwd: Path, timeout: int = 500):
    import os
    import subprocess

    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert r.returncode == 0, f"{' '.join(cmd)}\n{r.stderr[-3000:]}"
    return r


def _substitute(line: str, data: Path, out: Path) -> list[str]:
    """A README command with its paths and task pointed at the test's dataset and run directory."""
    line = line.replace("HF_HUB_OFFLINE=1 ", "")
    line = line.replace("data/letter_L_trials", str(data)).replace("outputs/act_letter_L", str(out))
    line = line.replace("=letter_L", f"={TASK}")
    return line.split()


@pytest.fixture(scope="module")
def tiny_act(state_dataset, tmp_path_factory) -> Path:
    """The README's lerobot-train command on the converted dataset, with a tiny ACT for two steps."""
    (line,) = readme_block("HF_HUB_OFFLINE=1 lerobot-train")
    assert "--policy.pretrained_backbone_weights=null" in line  # offline: no ImageNet download
    out = tmp_path_factory.mktemp("act") / "run"
    cmd = _substitute(line, state_dataset, out)
    cmd = (
        [_exe(cmd[0])]
        + [a for a in cmd[1:] if not a.startswith("--steps=")]
        + [
            "--steps=2",
            "--batch_size=2",
            "--num_workers=0",
            "--save_freq=2",
            "--policy.dim_model=32",
            "--policy.dim_feedforward=64",
            "--policy.n_encoder_layers=1",
            "--policy.n_decoder_layers=1",
            "--policy.n_vae_encoder_layers=1",
            "--policy.chunk_size=5",
            "--policy.n_action_steps=5",
        ]
    )
    _run(cmd, cwd=out.parent)
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert (ckpt / "model.safetensors").exists()
    return ckpt


@pytest.mark.slow
def test_readme_lerobot_eval_runs_as_written(state_dataset, tiny_act, tmp_path):
    """Exactly the README's lerobot-eval flags (values pointed at this test's files, one episode)."""
    (line,) = readme_block("lerobot-eval --env.type=gfvla_blocks")
    cmd = _substitute(line, state_dataset, tiny_act.parents[2])
    cmd = [_exe(cmd[0])] + [
        a if not a.startswith("--eval.n_episodes=") else "--eval.n_episodes=1" for a in cmd[1:]
    ]
    assert {a.split("=")[0] for a in cmd[1:]} == {a.split("=")[0] for a in line.split()[1:]}  # no extra flag
    _run(cmd, cwd=tmp_path)
    (info_file,) = (tmp_path / "outputs" / "eval").rglob("eval_info.json")
    info = json.loads(info_file.read_text())
    assert info["overall"]["n_episodes"] == 1 and info["per_task"][0]["task_group"] == "gfvla_blocks"


@pytest.mark.slow
def test_eval_recording_writes_a_dataset(state_dataset, tiny_act, tmp_path):
    from lerobot.datasets import LeRobotDataset

    out = tmp_path / "eval"
    _run(
        [
            _exe("lerobot-eval"),
            f"--policy.path={tiny_act}",
            "--env.type=gfvla_blocks",
            f"--env.task={TASK}",
            f"--env.dataset_root={state_dataset}",
            "--env.episode_length=4",
            "--policy.device=cpu",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--eval.recording=true",
            f"--output_dir={out}",
        ],
        cwd=tmp_path,
    )
    ds = LeRobotDataset("local/rec", root=out / "recordings" / "gfvla_blocks_0", video_backend="pyav")
    assert ds.meta.total_episodes == 1 and ds.meta.total_frames == 4 and ds.fps == 5
    assert {"agent_pos", "environment_state", "scene_graph", "action"} <= set(ds.features)


@pytest.mark.slow
def test_eval_policy_reports_the_papers_metrics(state_dataset, tiny_act, tmp_path):
    out = tmp_path / "metrics.json"
    r = _run(
        [
            _exe("gfvla"),
            "sim",
            "eval-policy",
            f"--policy.path={tiny_act}",
            "--task",
            TASK,
            "--episodes",
            "2",
            "--dataset-root",
            str(state_dataset),
            "--episode-length",
            "3",
            "--out",
            str(out),
        ],
        cwd=tmp_path,
    )
    for label in ("TSR (task success)", "GSR (grasp success)", "PSR (place success)", "6DPE position"):
        assert label in r.stdout
    res = json.loads(out.read_text())
    assert res["episodes"] == 2 and [x["seed"] for x in res["runs"]] == [1000, 1001]
    assert all(x["steps"] == 3 for x in res["runs"]) and res["policy_type"] == "act"
    assert res["success_rate"] == 0.0 and res["grasps"] == sum(
        e["kind"] == "grasp" for x in res["runs"] for e in x["events"]
    )
    assert len(res["runs"][0]["pose_error_6d"]) == 1  # one goal block: its error at the end of the episode


@pytest.mark.slow
def test_eval_policy_live_view_writes_one_recording_per_episode(state_dataset, tiny_act, tmp_path):
    """`--view FILE.rrd`: the run's episodes watched live, one recording each, the metrics unchanged."""
    from rerun.experimental import RrdReader

    out = tmp_path / "live.rrd"
    base = [_exe("gfvla"), "sim", "eval-policy", f"--policy.path={tiny_act}", "--task", TASK]
    base += ["--episodes", "2", "--dataset-root", str(state_dataset), "--episode-length", "3"]
    r = _run([*base, "--view", str(out)], cwd=tmp_path)
    assert "TSR (task success)" in r.stdout and f"live view: {out}" in r.stderr
    reader = RrdReader(out)
    assert len(reader.recordings()) == 2
    paths = {ch.entity_path.lstrip("/") for ch in reader.stream(store=reader.recordings()[1])}
    assert {"graph", "world/relations", "action/left/x", "episode"} <= paths
    import subprocess

    bad = subprocess.run([*base, "--view", str(tmp_path / "live.txt")], capture_output=True, text=True)
    assert bad.returncode == 2 and "live.txt" in bad.stderr and ".rrd" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and not (tmp_path / "live.txt").exists()


def test_eval_policy_refuses_a_policy_the_env_cannot_feed(tiny_act, tmp_path):
    from lerobot_env_gfvla.evaluate_policy import PolicyEvalOptions, eval_policy

    # without the dataset the env gives no environment_state and no scene graph: the policy wants them
    one_line_error(
        GfvlaError,
        lambda: eval_policy(PolicyEvalOptions(tiny_act, TASK, 1)),
        "policy input",
        "--dataset-root",
    )
    one_line_error(GfvlaError, lambda: eval_policy(PolicyEvalOptions(tmp_path, TASK, 1)), "config.json")


def test_scene_graph_without_a_dataset():
    """--env.scene_graph=true: the graph over the two grippers and the task's blocks."""
    import lerobot  # noqa: F401
    from lerobot.envs.utils import env_to_policy_features

    from lerobot_env_gfvla.configuration import GfvlaBlocksEnvConfig
    from lerobot_env_gfvla.env import GfvlaBlocksEnv

    cfg = GfvlaBlocksEnvConfig(task=TASK, scene_graph=True, obs_type="agent_pos")
    n = 3  # two grippers, one block
    assert env_to_policy_features(cfg)["observation.scene_graph"].shape == (8 * n + 4 * n * n,)
    env = GfvlaBlocksEnv(**{k: v for k, v in cfg.gym_kwargs.items() if k != "max_episode_steps"})
    obs, _ = env.reset(seed=0)
    g = obs["scene_graph"]
    assert g.shape == (8 * n + 4 * n * n,) and g[8 * n :].sum() == 0  # no relation at rest
    assert list(g[5:8]) == [1.0, 1.0, 0.0] and list(g[16 + 5 : 16 + 8]) == [
        1.0,
        0.0,
        1.0,
    ]  # valid hand / object
    env.close()


def test_online_engine_config_gives_the_envs_graph(trials):
    """Converted with recipes/engine_online.yaml, the dataset's scene-graph edges appear when the env's do."""
    from gfvla_cli.main import main

    out = trials.parent / "data_online"
    assert (
        main(
            [
                "convert",
                "trials",
                str(trials),
                "--out",
                str(out),
                "--map",
                str(REPO / "recipes" / "gfvla_sim_trials_no_cameras.yaml"),
                "--fps",
                "5",
                "--config",
                str(REPO / "recipes" / "engine_online.yaml"),
                "--no-progress",
            ]
        )
        == 0
    )
    env, n, ds_graph, env_graph = replay_graphs(out)
    env.close()
    env_edges = np.array([g[8 * n :] for g in env_graph])
    ds_edges = ds_graph[: len(env_edges), 8 * n :]
    differ = np.flatnonzero(np.abs(env_edges - ds_edges).sum(axis=1) > 0)
    assert env_edges.sum() > 0
    assert len(differ) <= 2, f"edges differ at frames {differ.tolist()} of {len(env_edges)}"  # sampling phase


def test_the_env_runs_the_engine_the_dataset_was_converted_with_causally():
    """An offline or online dataset: the online engine at lookahead 0; a dataset made with the windowed causal
    machine: that machine, so that a policy trained on it sees what it was trained on."""
    from gfvla_data.config import EngineConfig
    from lerobot_env_gfvla.scene_graph_obs import causal_config

    for recipe in ("engine_online.yaml", None):
        cfg = EngineConfig.from_file(REPO / "recipes" / recipe) if recipe else EngineConfig()
        online = causal_config(dataclasses.replace(cfg, lookahead_frames=4) if recipe else cfg)
        assert online.online and online.window_mode == "causal" and online.lookahead_frames == 0
    windowed = causal_config(EngineConfig.from_file(REPO / "recipes" / "engine_causal_window.yaml"))
    assert not windowed.online and windowed.window_mode == "causal" and not windowed.refine_boundaries
