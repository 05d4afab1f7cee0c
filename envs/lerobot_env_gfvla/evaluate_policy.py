"""`gfvla sim eval-policy`: the paper's metrics (TSR, GSR, PSR, 6DPE) for a trained LeRobot policy in the block world.

`lerobot-eval` keeps only success and reward per episode. This runs the same thing — LeRobot's `make_env`,
`make_policy`, `make_pre_post_processors`, `make_env_pre_post_processors` and `rollout`, one episode per seed —
and after each rollout reads the finished episode's events (grasps, places) and goal-pose errors from the env
(`GfvlaBlocksEnv.last_episode`: the vector env resets an episode within the step that ends it). Any LeRobot
policy works (ACT, diffusion, gfvla, ...).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gfvla_data.errors import GfvlaError
from lerobot_env_gfvla.evaluate import summarize


@dataclass
class PolicyEvalOptions:
    policy_path: Path
    task: str
    episodes: int = 10
    seed: int = 1000
    dataset_root: Path | None = None  # the training dataset: the env's observations follow it
    device: str = "cpu"
    episode_length: int | None = None
    progress: bool = True
    # A live view: called with the policy, returns a `live_graph.LiveSink` fed while the episodes run.
    live_sink: Callable[[Any], Any] | None = None


def _check(opts: PolicyEvalOptions) -> None:
    if opts.episodes < 1:
        raise GfvlaError(f"--episodes {opts.episodes}: need at least 1 episode")
    cfg = Path(opts.policy_path) / "config.json"
    if not cfg.is_file():
        raise GfvlaError(
            f"--policy.path {opts.policy_path}: no config.json; pass a checkpoint's pretrained_model "
            "folder, e.g. outputs/RUN/checkpoints/last/pretrained_model"
        )


def check_policy_inputs_match(policy_cfg, env_cfg) -> None:
    """One line naming both sides when the policy needs an observation the env does not give."""
    from lerobot.envs.utils import env_to_policy_features

    env_features = env_to_policy_features(env_cfg)
    need = [k for k in policy_cfg.input_features if k not in env_features]
    if need:
        raise GfvlaError(
            f"policy input {need[0]} is not among env gfvla_blocks' observations "
            f"{sorted(env_features)}; pass --dataset-root with the policy's training dataset so the env "
            "follows it"
        )
    for k, ft in policy_cfg.input_features.items():
        if tuple(ft.shape) != tuple(env_features[k].shape):
            raise GfvlaError(
                f"policy input {k} has shape {tuple(ft.shape)}, env gfvla_blocks gives "
                f"{tuple(env_features[k].shape)}; pass the policy's training dataset as --dataset-root"
            )


def eval_policy(opts: PolicyEvalOptions) -> dict:
    """Roll the policy out for `episodes` seeds (seed, seed+1, ...) and return the metrics dict."""
    _check(opts)
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_eval import rollout
    from lerobot.utils.import_utils import register_third_party_plugins
    from tqdm import tqdm

    from lerobot_env_gfvla.configuration import GfvlaBlocksEnvConfig

    env_cfg = GfvlaBlocksEnvConfig(
        task=opts.task,
        episode_length=opts.episode_length,
        dataset_root=str(opts.dataset_root) if opts.dataset_root else None,
    )
    register_third_party_plugins()  # policy plugins (lerobot_policy_*), as lerobot-eval does: --policy.type=gfvla
    policy_cfg = PreTrainedConfig.from_pretrained(str(opts.policy_path))
    policy_cfg.pretrained_path = str(opts.policy_path)
    policy_cfg.device = opts.device
    check_policy_inputs_match(policy_cfg, env_cfg)
    envs = make_env(env_cfg, n_envs=1, use_async_envs=False)
    vec = next(iter(next(iter(envs.values())).values()))
    try:
        policy = make_policy(cfg=policy_cfg, env_cfg=env_cfg)
        policy.eval()
        pre, post = make_pre_post_processors(
            policy_cfg=policy_cfg,
            pretrained_path=str(opts.policy_path),
            preprocessor_overrides={"device_processor": {"device": str(policy.config.device)}},
        )
        env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
        watcher = None
        if opts.live_sink is not None:
            from lerobot_env_gfvla.live_graph import LiveGraphWatcher

            watcher = LiveGraphWatcher(
                opts.live_sink(policy), plan_source=lambda: getattr(policy, "last_generated_plans", None)
            )
            vec.envs[0].unwrapped.watchers.append(watcher)
        runs = []
        for i in tqdm(range(opts.episodes), desc=f"policy {opts.task}", disable=not opts.progress):
            with torch.no_grad():
                rollout(vec, policy, env_pre, env_post, pre, post, seeds=[opts.seed + i])
            env = vec.envs[0].unwrapped
            # the vector env resets an episode within the step that ends it: the finished one is last_episode
            run = env.episode_summary() if env.steps > 0 else env.last_episode
            runs.append(dict(run, seed=opts.seed + i))
        if watcher is not None:
            watcher.finish(vec.envs[0].unwrapped)
        family = vec.envs[0].unwrapped.layout.task.family
        plan_info = getattr(policy, "plan_info", None)  # GF-VLA: generated plans and those that did not parse
    finally:
        vec.close()
    out = summarize(opts.task, family, runs, opts.seed)
    out.update(
        policy=str(opts.policy_path),
        policy_type=policy_cfg.type,
        dataset_root=str(opts.dataset_root) if opts.dataset_root else None,
        mean_steps=float(sum(r["steps"] for r in runs) / len(runs)),
        runs=runs,
    )
    if plan_info is not None:
        out["plan_info"] = plan_info
    return out


def table(result: dict) -> str:
    """The printed summary: one metric per line, counts beside rates."""

    def pct(x):
        return "-" if x is None else f"{100 * x:.1f} %"

    succ = sum(r["success"] for r in result["runs"])
    pe = result["pose_error_6d"]
    rows = [
        ("task", result["task"]),
        ("policy", f"{result['policy_type']} {result['policy']}"),
        ("episodes", str(result["episodes"])),
        (
            "TSR (task success)",
            f"{pct(result['success_rate'])} ({succ}/{result['episodes']}; 95 % interval "
            f"{pct(result['success_ci95'][0])} to {pct(result['success_ci95'][1])})",
        ),
        ("GSR (grasp success)", f"{pct(result['gsr'])} of {result['grasps']} grasps"),
        ("PSR (place success)", f"{pct(result['psr'])} of {result['places']} places"),
        (
            "6DPE position",
            "-"
            if pe["pos_m_mean"] is None
            else f"{1000 * pe['pos_m_mean']:.1f} mm mean, {1000 * pe['pos_m_median']:.1f} mm median",
        ),
        ("6DPE rotation", "-" if pe["rot_deg_mean"] is None else f"{pe['rot_deg_mean']:.2f} deg"),
        ("mean steps", f"{result['mean_steps']:.1f}"),
    ]
    if "plan_info" in result:
        info = result["plan_info"]
        rows.append(("generated plans", f"{info['generated']}, {info['parse_failures']} did not parse"))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def write_json(result: dict, path: Path) -> None:
    path = Path(path)
    if path.exists():
        raise GfvlaError(f"{path}: already exists; choose a new --out")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=1))
    tmp.replace(path)
