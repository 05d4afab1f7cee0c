"""Speed of the GF-VLA policy on this CPU, beside ACT and diffusion on the same dataset, machine and process.

Prints, for GF-VLA's tiny, default (h128 x 2, what recipes/gfvla_single_hand_move.sh trains) and a larger (h256 x 4)
configuration, for ACT (LeRobot's defaults, no pretrained ResNet weights, as it trains offline, and the recipe's
smaller one) and for diffusion (the recipe's: horizon 16, U-Net 128/256/512, LeRobot's 100 denoising steps):
(1) training step (forward + backward + AdamW, batch 8, preprocessed batches held in memory so that video decoding
    is left out): median seconds per step and samples/s; GF-VLA's plan and action steps separately (they alternate);
(2) `select_action` latency over 30 env steps after a reset: p50 / p95 in ms (chunked policies compute on one call
    in n_action_steps and pop a queue otherwise: GF-VLA every 5 calls, ACT every 100 (recipe: 5), diffusion every
    8), the time of one chunk
    (`predict_action_chunk`, median of 10), and GF-VLA's plan generation, which runs once per episode (an
    untrained model never writes the end token, so this is the worst case: max_plan_len bytes);
(3) the ratios GF-VLA / ACT (train step time, chunk time).
The 5 Hz control loop needs `select_action` p95 within 200 ms.
The dataset is two expert trials of single_hand_move recorded at 160x120 and converted with gfvla (or --dataset).
One CPU thread, pinned to one core; medians over --repeats steps. For information: no target.

    .venv/bin/python benchmarks/bench_policy.py [--dataset DIR] [--repeats 10]
    .venv/bin/python benchmarks/bench_policy.py --checkpoint CKPT --dataset ITS_DATASET   # a trained policy
"""

from __future__ import annotations

import os

from _report import record

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

TINY = dict(hidden_size=64, num_hidden_layers=2, num_attention_heads=2, intermediate_size=172)
LARGER = dict(hidden_size=256, num_hidden_layers=4, num_attention_heads=4, intermediate_size=688)
# The sizes recipes/gfvla_single_hand_move.sh compares GF-VLA's default with.
RECIPE_ACT = dict(
    dim_model=128,
    dim_feedforward=512,
    n_encoder_layers=2,
    n_vae_encoder_layers=2,
    chunk_size=10,
    n_action_steps=5,
)
RECIPE_DIFFUSION = dict(
    horizon=16,
    n_action_steps=8,
    down_dims=(128, 256, 512),
    pretrained_backbone_weights=None,
    noise_scheduler_type="DDIM",
    num_inference_steps=10,
)
BATCH = 8


def make_dataset(tmp: Path) -> Path:
    import argparse as ap

    from gfvla_conversion.cli import add_parser
    from lerobot_env_gfvla.record_trials import record_trials

    record_trials("single_hand_move", 2, tmp / "trials", seed=0, width=160, height=120, progress=False)
    parser = ap.ArgumentParser(prog="gfvla")
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        [
            "convert",
            "trials",
            str(tmp / "trials"),
            "--out",
            str(tmp / "data"),
            "--map",
            str(Path(__file__).parents[1] / "recipes" / "gfvla_sim_trials.yaml"),
            "--repo-id",
            "local/bench_policy",
            "--no-progress",
        ]
    )
    args.func(args)
    return tmp / "data"


def build(cfg, meta, root: Path):
    import torch
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    policy = make_policy(cfg, ds_meta=meta)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    ds = LeRobotDataset(
        meta.repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta), video_backend="pyav"
    )
    loader = torch.utils.data.DataLoader(
        ds, batch_size=BATCH, shuffle=True, generator=torch.Generator().manual_seed(0)
    )
    batches = [pre(b) for b, _ in zip(loader, range(4))]
    return policy, pre, batches, ds


def train_steps(policy, batches, repeats: int) -> dict[str, list[float]]:
    import torch

    params = policy.get_optim_params()
    opt = torch.optim.AdamW(params, lr=1e-4)
    policy.train()
    times: dict[str, list[float]] = {}
    for i in range(repeats + 2):
        batch = batches[i % len(batches)]
        t = time.perf_counter()
        loss, out = policy.forward(batch)
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        dt = time.perf_counter() - t
        if hasattr(policy, "update"):
            policy.update()
        kind = "+".join(sorted(k for k in (out or {}) if k in ("plan_loss", "action_loss"))) or "step"
        if i >= 2:  # the first steps pay for allocations
            times.setdefault(kind, []).append(dt)
    return times


def latency(policy, pre, ds, steps: int = 30) -> tuple[list[float], float | None, float]:
    import torch

    sample = ds[0]
    # a policy with n_obs_steps > 1 (diffusion) gets a history from the dataset; the env gives one step at a time
    last = (lambda v: v[-1]) if getattr(policy.config, "n_obs_steps", 1) > 1 else (lambda v: v)
    obs = {
        k: last(v)[None]
        for k, v in sample.items()
        if k.startswith("observation.") and isinstance(v, torch.Tensor)
    }
    obs["task"] = [sample["task"]]  # a batch of one, as lerobot-eval's vector env gives it
    batch = {k: v for k, v in pre(obs).items() if k.startswith("observation.")}
    policy.eval()
    policy.reset()
    times, first = [], None
    for i in range(steps):
        t = time.perf_counter()
        policy.select_action(batch)
        dt = time.perf_counter() - t
        if i == 0 and getattr(policy.config, "use_cot", False):
            first = dt  # plan generation + the first chunk
        else:
            times.append(dt)
    chunk = []
    for _ in range(10):  # the plan stays cached within the episode
        if getattr(policy.config, "n_obs_steps", 1) > 1:
            policy.reset()  # diffusion stacks its observation history in select_action: the call after a reset
            t = time.perf_counter()  # computes one chunk
            policy.select_action(batch)
        else:
            t = time.perf_counter()
            policy.predict_action_chunk(batch)
        chunk.append(time.perf_counter() - t)
    return times, first, statistics.median(chunk)


def time_checkpoint(path: Path, meta, root: Path) -> int:
    """A trained policy's latency: its plan is as long as it learned to write, not max_plan_len."""
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.datasets import LeRobotDataset
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    cfg = PreTrainedConfig.from_pretrained(str(path))
    cfg.pretrained_path, cfg.device = str(path), "cpu"
    policy = make_policy(cfg, ds_meta=meta)
    pre, _ = make_pre_post_processors(cfg, pretrained_path=str(path))
    ds = LeRobotDataset(meta.repo_id, root=root, video_backend="pyav")
    with torch.no_grad():
        lat, first, chunk = latency(policy, pre, ds)
    plans = getattr(policy, "last_generated_plans", [])
    print(
        f"{cfg.type} {path}: select_action p50 {1e3 * pct(lat, 0.5):.1f} ms, p95 {1e3 * pct(lat, 0.95):.1f} ms, "
        f"one chunk {1e3 * chunk:.1f} ms"
        + (
            f" | first call (plan generation, {len(plans[0].encode())} bytes) {first:.2f} s"
            if first is not None and plans
            else ""
        )
    )
    return 0


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--dataset", type=Path, help="a converted gfvla trials dataset (default: record and convert two)"
    )
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument(
        "--checkpoint",
        type=Path,
        help="only time a trained checkpoint's `select_action` and first call "
        "(its plan generation) on --dataset, its training dataset",
    )
    args = ap.parse_args()
    if args.checkpoint is not None and args.dataset is None:
        print("--checkpoint needs --dataset (the checkpoint's training dataset)", file=sys.stderr)
        return 2
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        print("note: could not pin to one CPU")
    import torch

    torch.set_num_threads(1)
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

    from lerobot_policy_gfvla import GfvlaConfig

    with tempfile.TemporaryDirectory() as tmp:
        root = args.dataset or make_dataset(Path(tmp))
        meta = LeRobotDatasetMetadata("local/bench_policy", root=root)
        stride = max(1, round(meta.fps / 5))
        configs = {
            "gfvla tiny": GfvlaConfig(device="cpu", push_to_hub=False, action_stride=stride, **TINY),
            "gfvla default": GfvlaConfig(device="cpu", push_to_hub=False, action_stride=stride),
            "gfvla h256x4": GfvlaConfig(device="cpu", push_to_hub=False, action_stride=stride, **LARGER),
            "act": ACTConfig(device="cpu", push_to_hub=False, pretrained_backbone_weights=None),
            "act recipe": ACTConfig(
                device="cpu", push_to_hub=False, pretrained_backbone_weights=None, **RECIPE_ACT
            ),
            "diffusion recipe": DiffusionConfig(device="cpu", push_to_hub=False, **RECIPE_DIFFUSION),
        }
        if args.checkpoint is not None:
            return time_checkpoint(args.checkpoint, meta, root)
        rows = {}
        for name, cfg in configs.items():
            policy, pre, batches, ds = build(cfg, meta, root)
            steps = train_steps(policy, batches, args.repeats)
            lat, first, chunk = latency(policy, pre, ds)
            med = {k: statistics.median(v) for k, v in steps.items()}
            mean_step = statistics.mean(med.values())  # alternating heads: the average of one step of each
            rows[name] = {
                "params_M": sum(p.numel() for p in policy.parameters()) / 1e6,
                "step_s": med,
                "mean_step_s": mean_step,
                "samples_per_s": BATCH / mean_step,
                "select_p50_ms": 1e3 * pct(lat, 0.5),
                "select_p95_ms": 1e3 * pct(lat, 0.95),
                "chunk_ms": 1e3 * chunk,
                "plan_generation_s": first,
            }
            print(
                f"{name:12s} {rows[name]['params_M']:6.2f} M params | train step "
                + ", ".join(f"{k} {v:.3f} s" for k, v in med.items())
                + f" | {rows[name]['samples_per_s']:.1f} samples/s | select_action p50 "
                f"{rows[name]['select_p50_ms']:.1f} ms, p95 {rows[name]['select_p95_ms']:.1f} ms, one chunk "
                f"{rows[name]['chunk_ms']:.1f} ms"
                + (f" | first call (plan generation) {first:.2f} s" if first is not None else ""),
                flush=True,
            )
        act = rows["act"]
        for name in ("gfvla tiny", "gfvla default", "gfvla h256x4"):
            r = rows[name]
            print(
                f"{name} / act: train step time {r['mean_step_s'] / act['mean_step_s']:.2f}x, "
                f"one chunk {r['chunk_ms'] / act['chunk_ms']:.2f}x"
            )
        print(json.dumps({"dataset_fps": meta.fps, "batch": BATCH, "rows": rows}, default=float))
        for name, r in rows.items():
            # the 5 Hz loop leaves 200 ms per env step; the default configuration must fit it
            target = "p95 <= 200 ms" if name == "gfvla default" else ""
            record(
                f"{name}: training samples/s; `select_action` p50 / p95; one action chunk (batch {BATCH}, one "
                "thread)",
                f"{r['samples_per_s']:.1f}; {r['select_p50_ms']:.0f} / {r['select_p95_ms']:.0f} ms; "
                f"{r['chunk_ms']:.0f} ms",
                target=target,
                met=(r["select_p95_ms"] <= 200) if target else None,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
