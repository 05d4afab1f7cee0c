"""GF-VLA through LeRobot's own commands on a converted trials dataset of the block world (two expert trials of
single_hand_move, 32x24 cameras, converted the documented way: at the env's 5 Hz control rate): lerobot-train
(both sub-losses logged and falling), --resume (the head schedule continues), lerobot-eval on gfvla_blocks with the
env following the dataset (cameras, block poses, the causal scene graph), accelerate launch with two CPU
processes, and both through SLURM (recipes/gfvla_train_slurm.sh on the real one-node cluster: two jobs, the second
resuming the first's checkpoint)."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from filelock import FileLock

from fixtures.slurm import cluster_partition, queued, wait_until  # noqa: F401 (the fixture slurm_partition)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]
ROOT = Path(__file__).resolve().parents[2]
ENV = {
    **os.environ,
    "HF_HUB_OFFLINE": "1",
    "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
    "OMP_NUM_THREADS": "1",
}
TINY_FLAGS = [
    "--policy.hidden_size=32",
    "--policy.num_hidden_layers=2",
    "--policy.num_attention_heads=2",
    "--policy.intermediate_size=64",
    "--policy.chunk_size=4",
    "--policy.n_action_steps=2",
    "--policy.image_height=24",
    "--policy.image_width=32",
    "--policy.image_token_rows=2",
    "--policy.image_token_cols=2",
    "--policy.plan_every=2",
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
]


def exe(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def run(
    cmd: list[str], timeout: int = 400, env: dict | None = None, on_timeout=None
) -> subprocess.CompletedProcess:
    """Runs `cmd`; past `timeout` every process under it is stopped, and the failure shows where each was: its
    Python stack (faulthandler, on SIGABRT) and, from `on_timeout()`, whatever else tells why (job logs)."""
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**ENV, "PYTHONFAULTHANDLER": "1", **(env or {})},
        cwd=ROOT,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        tree = stop_tree(proc.pid)
        extra = on_timeout() if on_timeout else ""
        out, err = proc.communicate()
        pytest.fail(
            f"{Path(cmd[0]).name} ran past {timeout} s\nprocesses:\n{tree}\n{extra}\n"
            f"stdout: {out[-1500:]}\nstderr: {err[-8000:]}",
            pytrace=False,
        )
    r = subprocess.CompletedProcess(cmd, proc.returncode, out, err)
    assert r.returncode == 0, (r.stdout[-1500:], r.stderr[-3000:])
    return r


def stop_tree(pid: int) -> str:
    """SIGABRT (a stack dump, PYTHONFAULTHANDLER) then SIGKILL to `pid` and all its descendants, also those in
    sessions of their own (torch's elastic agent starts each rank in a new session, out of the group's reach).
    Returns the tree as it was: pid, status, command line."""
    import psutil

    try:
        root = psutil.Process(pid)
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return "(gone)"
    lines = []
    for p in procs:
        try:
            lines.append(f"{p.pid} ppid={p.ppid()} {p.status()} {' '.join(p.cmdline())[:200]}")
        except psutil.Error:
            pass
    for p in reversed(procs):  # the ranks first: their launcher must not kill them before they dump
        with contextlib.suppress(psutil.Error):
            p.send_signal(signal.SIGABRT)
    time.sleep(3)
    for p in procs:
        with contextlib.suppress(psutil.Error):
            p.kill()
    return "\n".join(lines)


def built_once(tmp_path_factory, worker_id: str, name: str, build) -> Path:
    """`build(folder)` runs once per pytest run, also when pytest-xdist spreads this module over workers (they
    share the run's base folder; the xdist documentation's pattern)."""
    if worker_id == "master":
        folder = tmp_path_factory.mktemp(name)
        build(folder)
        return folder
    folder = tmp_path_factory.getbasetemp().parent / name
    with FileLock(f"{folder}.lock"):
        if not (folder / ".built").exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            build(folder)
            (folder / ".built").touch()
    return folder


def record_and_convert(base: Path, episodes: int, topic_map: str, *options) -> None:
    """`episodes` expert trials of single_hand_move (seeds from 0, 32x24 cameras) into base/trials, converted at the
    env's 5 Hz into base/data with the converter's own CLI parser, as `gfvla convert trials` runs it."""
    from fixtures.cli import cli
    from lerobot_env_gfvla.record_trials import record_trials

    record_trials("single_hand_move", episodes, base / "trials", seed=0, width=32, height=24, progress=False)
    cli(
        "convert",
        "trials",
        base / "trials",
        "--out",
        base / "data",
        "--map",
        ROOT / "recipes" / topic_map,
        *options,
        "--repo-id",
        "local/single_hand_move",
        "--fps",
        "5",
        "--no-progress",
    )


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, worker_id) -> Path:
    def build(base: Path) -> None:
        record_and_convert(base, 2, "gfvla_sim_trials.yaml")

    return built_once(tmp_path_factory, worker_id, "gfvla_policy_dataset", build) / "data"


def free_port() -> int:
    """A port for the ranks to meet on: the default 29500 may be taken by another run on the machine."""
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def stride_flag(dataset: Path) -> str:
    fps = json.loads((dataset / "meta" / "info.json").read_text())["fps"]
    return f"--policy.action_stride={fps // 5}"


def train(
    dataset: Path,
    out: Path,
    steps: int,
    *extra: str,
    launcher: list[str] | None = None,
    env: dict | None = None,
):
    cmd = [
        *(launcher or [exe("lerobot-train")]),
        "--dataset.repo_id=local/single_hand_move",
        f"--dataset.root={dataset}",
        "--dataset.video_backend=pyav",
        "--policy.type=gfvla",
        stride_flag(dataset),
        *TINY_FLAGS,
        f"--steps={steps}",
        "--batch_size=4",
        "--num_workers=0",
        f"--save_freq={steps}",
        "--log_freq=2",
        "--env_eval_freq=0",
        "--seed=0",
        f"--output_dir={out}",
        *extra,
    ]
    return run(cmd, env=env)


def logged(text: str, key: str) -> list[float]:
    return [float(v) for v in re.findall(rf"\b{key}:([0-9.]+)", text)]


def train_step_of(checkpoint: Path) -> int:
    from safetensors.torch import load_file

    return int(load_file(checkpoint / "pretrained_model" / "model.safetensors")["train_step"])


@pytest.fixture(scope="module")
def trained(dataset, tmp_path_factory, worker_id):
    """A 16-step run, read-only for the tests (the resume test works on a copy)."""

    def build(folder: Path) -> None:
        r = train(dataset, folder / "run", 16, "--policy.optimizer_lr=1e-3")
        (folder / "train.log").write_text(r.stdout + r.stderr)

    folder = built_once(tmp_path_factory, worker_id, "gfvla_policy_trained", build)
    return folder / "run", (folder / "train.log").read_text()


def test_lerobot_train_logs_both_sub_losses_and_both_fall(trained):
    out, log = trained
    plan, action = logged(log, "plan_loss"), logged(log, "action_loss")
    assert len(plan) == len(action) == 8  # every log window of 2 steps holds one step of each head
    for losses in (plan, action):  # the last two windows against the first two
        assert sum(losses[-2:]) < sum(losses[:2]), (plan, action)
    assert train_step_of(out / "checkpoints" / "last") == 16
    model = out / "checkpoints" / "last" / "pretrained_model"
    cfg = json.loads((model / "config.json").read_text())
    assert cfg["type"] == "gfvla" and cfg["scene_graph_dim"] == 60
    assert "observation.scene_graph" not in cfg["input_features"]  # kept out of the normalizer


def test_resume_continues_the_head_schedule(trained, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(trained[0], out, symlinks=True)
    config = out / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    r = run(
        [
            exe("lerobot-train"),
            f"--config_path={config}",
            "--resume=true",
            f"--output_dir={out}",
            "--steps=20",
            "--log_freq=1",
            "--save_freq=20",
        ]
    )
    log = r.stdout + r.stderr
    first = next(line for line in log.splitlines() if re.search(r"\bstep:17\b", line))
    assert (
        "train_step:16.000" in first and "plan_loss" in first and "action_loss" not in first
    )  # step 16 is even
    assert train_step_of(out / "checkpoints" / "last") == 20


def test_lerobot_eval_on_gfvla_blocks_writes_eval_info(dataset, trained, tmp_path):
    out, _ = trained  # with graph tokens: the env computes observation.scene_graph with the dataset's roster
    model = out / "checkpoints" / "last" / "pretrained_model"
    r = run(
        [
            exe("lerobot-eval"),
            f"--policy.path={model}",
            "--policy.device=cpu",
            "--env.type=gfvla_blocks",
            "--env.task=single_hand_move",
            f"--env.dataset_root={dataset}",
            "--env.episode_length=3",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            f"--output_dir={tmp_path / 'eval'}",
        ]
    )
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert "does not parse" in r.stdout + r.stderr  # a 16-step model writes no valid plan, and says so
    assert len(info["per_task"][0]["metrics"]["successes"]) == 1
    assert "pc_success" in info["overall"]


# The two multi-process trainings run on one xdist worker, one at a time (--dist loadgroup), so that four ranks
# never share the two cores. A rank that hung after training (torch's gloo teardown race) is what
# lerobot_policy_gfvla.distributed_exit prevents; a hang here shows every process's stack (run, stop_tree).
DISTRIBUTED = pytest.mark.xdist_group("distributed_training")


@DISTRIBUTED
def test_accelerate_launch_two_cpu_processes(dataset, tmp_path):
    # accelerate's --cpu flag selects its single-process launcher; --multi_gpu starts one process per rank
    # (torch.distributed, gloo on the CPU), which is what several GPUs get too.
    launcher = [
        exe("accelerate"),
        "launch",
        "--multi_gpu",
        "--num_processes",
        "2",
        "--num_machines",
        "1",
        "--main_process_port",
        str(free_port()),
        "--mixed_precision",
        "no",
        "--dynamo_backend",
        "no",
        exe("lerobot-train"),
    ]
    r = train(dataset, tmp_path / "run", 4, launcher=launcher, env={"CUDA_VISIBLE_DEVICES": ""})
    log = r.stdout + r.stderr
    assert "Effective batch size: 4 x 2 = 8" in log
    assert logged(log, "plan_loss") and logged(log, "action_loss")
    assert train_step_of(tmp_path / "run" / "checkpoints" / "last") == 4


@DISTRIBUTED
def test_train_and_resume_through_slurm(slurm_partition, dataset, tmp_path):
    """The recipe as a user runs it: job 1 trains 4 steps (accelerate launch, two CPU processes) and checkpoints;
    job 2 starts once job 1 completed and resumes from that checkpoint to step 6."""
    work = tmp_path / "work"
    policy = [f for f in TINY_FLAGS if not f.startswith(("--policy.device", "--policy.push_to_hub"))]
    run(
        ["bash", str(ROOT / "recipes" / "gfvla_train_slurm.sh"), str(work)],
        env={
            "SLURM_CONF": os.environ["SLURM_CONF"],  # set by the fixture, after ENV was taken
            "CPUS": "1",  # both processes on one allocated CPU: the conversion tests' jobs keep the other
            "PY": sys.executable,
            "DATASET": str(dataset),
            "REPO_ID": "local/single_hand_move",
            "PARTITION": slurm_partition,
            "STEPS": "4",
            "RESUME_STEPS": "6",
            "BATCH": "4",
            "MEM": "4G",
            "TIME": "00:15:00",
            "WAIT": "1",
            "POLICY_FLAGS": " ".join([stride_flag(dataset), *policy]),
            "TRAIN_FLAGS": "--log_freq=1 --seed=0",
        },
        on_timeout=lambda: slurm_state(work),
    )
    first, second = (work / "train_1.out").read_text(), (work / "train_2.out").read_text()
    for log in (first, second):
        assert "Effective batch size: 4 x 2 = 8" in log, log[-2000:]
    assert re.search(r"\bstep:1\b", first) and re.search(r"\bstep:4\b", first)
    steps = [int(n) for n in re.findall(r"\bstep:(\d+)\b", second)]
    assert steps and min(steps) == 5 and max(steps) == 6, steps  # continued, not started over
    assert train_step_of(work / "run" / "checkpoints" / "last") == 6
    # a job whose script has ended may show as RUNNING for a moment while SLURM completes it
    wait_until(lambda: queued("gfvla_train") == [], 30, "the training jobs to leave the queue")


def slurm_state(work: Path) -> str:
    """The queue, the node, both training jobs, and their logs after a SIGABRT (Python stacks): what a training
    run through SLURM that never ended was doing."""

    def sh(*cmd: str) -> str:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
        return f"$ {' '.join(cmd)}\n{r.stdout}{r.stderr}"

    parts = [sh("sinfo", "-N", "-l"), sh("squeue", "-l"), sh("scontrol", "show", "job")]
    jobs = subprocess.run(
        ["squeue", "--noheader", "--me", "--name=gfvla_train_1,gfvla_train_2", "--format=%i"],
        capture_output=True,
        text=True,
    ).stdout.split()
    for job in jobs:  # the job's processes (scontrol listpids) dump their Python stacks into its log
        listed = subprocess.run(["scontrol", "listpids", job], capture_output=True, text=True).stdout
        for pid in (int(w[0]) for w in map(str.split, listed.splitlines()) if w and w[0].isdigit()):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGABRT)
    time.sleep(3)
    subprocess.run(["scancel", "--name=gfvla_train_1,gfvla_train_2"], timeout=30)
    for name in ("train_1.out", "train_2.out"):
        log = work / name
        parts.append(f"{name}: " + (log.read_text(errors="replace")[-6000:] if log.exists() else "(absent)"))
    return "\n".join(parts)
