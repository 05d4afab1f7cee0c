"""GF-VLA's learning-rate schedule, registered with LeRobot as `--scheduler.type=gfvla_hold_then_anneal`.

A linear warm-up, the peak rate held, then a cosine to zero over the last `anneal_fraction` of the run. Holding keeps
a short run's progress (annealing over the whole run halves the mean rate: on one demo the plan loss was 0.19 after
200 such steps, 0.02-0.01 at steps 180-210 of a constant-rate run); annealing at the end makes the last steps,
whose weights are saved, small ones (at a constant rate the plan loss spikes now and then once it is small, and a
checkpoint can land in a spike).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lerobot.optim.schedulers import LRSchedulerConfig
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR

from lerobot_policy_gfvla.errors import GfvlaPolicyError


@LRSchedulerConfig.register_subclass("gfvla_hold_then_anneal")
@dataclass
class HoldThenAnnealSchedulerConfig(LRSchedulerConfig):
    num_warmup_steps: int = 0
    anneal_fraction: float = 0.25

    def __post_init__(self):
        if self.num_warmup_steps < 0:
            raise GfvlaPolicyError(f"scheduler num_warmup_steps={self.num_warmup_steps}: must be 0 or more")
        if not 0.0 < self.anneal_fraction <= 1.0:
            raise GfvlaPolicyError(f"scheduler anneal_fraction={self.anneal_fraction}: must be in (0, 1]")

    def build(self, optimizer: Optimizer, num_training_steps: int) -> LambdaLR:
        anneal = max(1, round(num_training_steps * self.anneal_fraction))
        start = max(self.num_warmup_steps, num_training_steps - anneal)
        warmup = self.num_warmup_steps

        def lr_lambda(step: int) -> float:
            if step < warmup:
                return step / warmup
            if step < start:
                return 1.0
            progress = (step - start) / max(1, num_training_steps - start)
            return max(0.0, 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress))))

        return LambdaLR(optimizer, lr_lambda, -1)
