"""A small convolutional stem: one camera image -> rows x cols image tokens (for configurations that fit a CPU)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class ImageStem(nn.Module):
    def __init__(self, hidden_size: int, height: int, width: int, rows: int, cols: int):
        super().__init__()
        self.size = (height, width)
        self.convs = nn.Sequential(
            nn.Conv2d(3, 32, 4, stride=4),
            nn.GELU(),  # 4x4 patches first: most of the cost is at full size
            nn.Conv2d(32, 64, 3, stride=2, padding=1),
            nn.GELU(),
            nn.Conv2d(64, 128, 3, stride=2, padding=1),
            nn.GELU(),
        )
        self.pool = nn.AdaptiveAvgPool2d((rows, cols))
        self.proj = nn.Linear(128, hidden_size)
        self.position = nn.Parameter(torch.zeros(rows * cols, hidden_size))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) in [0, 1] -> (B, rows * cols, hidden)."""
        x = image.float()
        if tuple(x.shape[-2:]) != self.size:
            x = F.interpolate(x, size=self.size, mode="bilinear", align_corners=False, antialias=True)
        x = self.pool(self.convs(x * 2.0 - 1.0))
        return self.proj(x.flatten(2).transpose(1, 2)) + self.position[None]
