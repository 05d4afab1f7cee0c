"""Training the GF-VLA policy for the planning experiment: one `lerobot-train` run per variant (the full model
and its three ablation switches) on the converted demos, with the same budget and configuration for each."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from gfvla_data.errors import GfvlaError

# The policy's three ablation switches (`GfvlaConfig.use_graph`, `use_cot`, `dual_head`) beside the full model.
VARIANTS: dict[str, dict[str, bool]] = {
    "gfvla": {},
    "no_graph": {"use_graph": False},
    "no_cot": {"use_cot": False},
    "single_head": {"dual_head": False},
}
REPO_ID = "local/gfvla_reproduce_demos"  # the converted demos have no Hub name; lerobot-train needs one


@dataclass(frozen=True)
class PolicyTraining:
    """One budget and one tiny in-code configuration for every variant (the policy's defaults otherwise: L1
    action chunks, LoRA r=8, the learning rate held and then annealed over the last quarter). `head_schedule`
    is the policy's: `alternate` trains the plan head on half of the steps, `joint` trains both heads on every step."""

    steps: int
    head_schedule: str = "alternate"
    hidden_size: int = 64
    num_hidden_layers: int = 2
    num_attention_heads: int = 2
    intermediate_size: int = 128
    batch_size: int = 4
    lr: float = 3e-3
    seed: int = 0
    variants: tuple[str, ...] = tuple(VARIANTS)
    # The rest of the model sized for the CPU: small image tokens, short action chunks at the env's 5 Hz.
    extra: dict[str, int] = field(
        default_factory=lambda: {
            "chunk_size": 4,
            "n_action_steps": 2,
            "image_height": 24,
            "image_width": 32,
            "image_token_rows": 2,
            "image_token_cols": 2,
        }
    )

    def __post_init__(self):
        if self.steps < 1:
            raise GfvlaError(f"--policy-steps {self.steps}: must be 1 or more")
        unknown = [v for v in self.variants if v not in VARIANTS]
        if unknown:
            raise GfvlaError(f"policy variants {unknown}: choose from {list(VARIANTS)}")

    def flags(self, variant: str, dataset_fps: int, max_plan_len: int) -> list[str]:
        """`--policy.*` and training flags of one variant's lerobot-train run."""
        policy = {
            "type": "gfvla",
            "device": "cpu",
            "push_to_hub": "false",
            "hidden_size": self.hidden_size,
            "num_hidden_layers": self.num_hidden_layers,
            "num_attention_heads": self.num_attention_heads,
            "intermediate_size": self.intermediate_size,
            **self.extra,
            "optimizer_lr": self.lr,
            "max_plan_len": max_plan_len,
            "action_stride": max(1, round(dataset_fps / 5)),
            "head_schedule": self.head_schedule,
            **{k: str(v).lower() for k, v in VARIANTS[variant].items()},
        }
        return [f"--policy.{k}={v}" for k, v in policy.items()] + [
            f"--steps={self.steps}",
            f"--batch_size={self.batch_size}",
            "--num_workers=0",
            f"--save_freq={self.steps}",
            f"--log_freq={self.log_freq}",
            "--env_eval_freq=0",
            f"--seed={self.seed}",
        ]

    @property
    def log_freq(self) -> int:
        # Even, so that every logged window of the alternating schedule holds steps of both heads.
        return max(2, self.steps // 20 // 2 * 2)

    def to_dict(self) -> dict:
        return asdict(self)


# Quick: both heads every step. On 3 one-demo tasks at 200 steps the alternating schedule's plans all broke
# (plan loss 0.16) and the joint schedule's all equalled their targets (0.006), in 104 s of training against 93 s.
QUICK_POLICY = PolicyTraining(steps=200, head_schedule="joint")
FULL_POLICY = PolicyTraining(steps=1000, hidden_size=128, num_attention_heads=4, intermediate_size=344)


def policy_training(
    quick: bool, steps: int | None = None, variants: list[str] | None = None
) -> PolicyTraining:
    """The quick or full preset, with `--policy-steps` / `--policy-variants` applied (checked in __post_init__)."""
    base = QUICK_POLICY if quick else FULL_POLICY
    return replace(
        base,
        steps=base.steps if steps is None else steps,
        variants=tuple(variants) if variants else base.variants,
    )


@dataclass(frozen=True)
class TrainedVariant:
    variant: str
    checkpoint: Path  # .../checkpoints/last/pretrained_model
    train_s: float
    plan_loss: tuple[float, float] | None  # first and last logged value
    action_loss: tuple[float, float] | None
    command: list[str]

    def to_dict(self) -> dict:
        return {
            "variant": self.variant,
            "checkpoint": str(self.checkpoint),
            "train_s": round(self.train_s, 1),
            "plan_loss": self.plan_loss,
            "action_loss": self.action_loss,
            "command": " ".join(self.command),
        }


def lerobot_train_command() -> str:
    exe = Path(sys.executable).with_name("lerobot-train")
    if not exe.exists():
        raise GfvlaError(
            f"lerobot-train is not installed next to {sys.executable}; install the set-up's packages "
            "(make setup) before --policy-plans"
        )
    return str(exe)


def _first_last(log: str, key: str) -> tuple[float, float] | None:
    values = [float(v) for v in re.findall(rf"\b{key}:([0-9.]+)", log)]
    return (values[0], values[-1]) if values else None


def train_variant(
    dataset: Path,
    out: Path,
    variant: str,
    training: PolicyTraining,
    max_plan_len: int,
    episodes: list[int] | None = None,
) -> TrainedVariant:
    """Runs `lerobot-train` for one variant into `out` (its output goes to `out.parent / <variant>.log`);
    refuses with the log's last line when the run fails."""
    fps = int(json.loads((dataset / "meta" / "info.json").read_text())["fps"])
    cmd = [
        lerobot_train_command(),
        f"--dataset.repo_id={REPO_ID}",
        f"--dataset.root={dataset}",
        "--dataset.video_backend=pyav",
        *training.flags(variant, fps, max_plan_len),
        f"--output_dir={out}",
    ]
    if episodes is not None:
        cmd.append(f"--dataset.episodes=[{','.join(str(e) for e in episodes)}]")
    log_path = out.parent / f"{variant}.log"
    t0 = time.perf_counter()
    with log_path.open("w") as log:
        proc = subprocess.run(
            cmd, stdout=log, stderr=subprocess.STDOUT, text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}
        )
    text = log_path.read_text()
    if proc.returncode != 0:
        last = next((line for line in reversed(text.splitlines()) if line.strip()), "no output")
        raise GfvlaError(
            f"lerobot-train for the {variant} variant failed ({last.strip()[:300]}); full log: {log_path}"
        )
    checkpoint = out / "checkpoints" / "last" / "pretrained_model"
    return TrainedVariant(
        variant,
        checkpoint,
        time.perf_counter() - t0,
        _first_last(text, "plan_loss"),
        _first_last(text, "action_loss"),
        cmd,
    )
