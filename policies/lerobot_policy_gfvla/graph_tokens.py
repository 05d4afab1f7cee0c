"""Graph tokens: one token per entity of the flat `gfvla_data.scene_graph.GraphEncoding` vector.

An entity's token sees its node features (x, y, z, sin/cos yaw, valid, is_hand, is_object) and, for each of the four
relations, its row (edges it is the source of) and its column (edges it is the target of) of the adjacency matrix,
so attention over the tokens sees who acts on whom. Padding slots (neither hand nor object) are masked out.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from gfvla_data.scene_graph import RELATIONS
from lerobot_policy_gfvla.errors import GfvlaPolicyError

SCENE_GRAPH_KEY = "observation.scene_graph"
NODE_FEATURES = 8
IS_HAND, IS_OBJECT = 6, 7


def entities_from_encoding_size(size: int) -> int:
    """N such that 8N + 4N^2 == size (the encoding's length); a one-line error otherwise."""
    r = len(RELATIONS)
    n = int(round((-NODE_FEATURES + math.sqrt(NODE_FEATURES**2 + 4 * r * size)) / (2 * r)))
    if n < 1 or NODE_FEATURES * n + r * n * n != size:
        raise GfvlaPolicyError(
            f"{SCENE_GRAPH_KEY} has length {size}, which is not 8N + 4N^2 for any N; it must be "
            "gfvla's scene-graph encoding (gfvla_data.scene_graph.GraphEncoding)"
        )
    return n


def entity_features(vec: torch.Tensor, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 8N + 4N^2) -> per-entity features (B, N, 8 + 8N) and the entity mask (B, N)."""
    b = vec.shape[0]
    nodes = vec[:, : NODE_FEATURES * n].reshape(b, n, NODE_FEATURES)
    adj = vec[:, NODE_FEATURES * n :].reshape(b, len(RELATIONS), n, n)
    rows = adj.permute(0, 2, 1, 3).reshape(b, n, -1)  # [b, i, r*N + j] = edge i -> j of relation r
    cols = adj.permute(0, 3, 1, 2).reshape(b, n, -1)  # [b, i, r*N + j] = edge j -> i of relation r
    mask = (nodes[..., IS_HAND] + nodes[..., IS_OBJECT]) > 0.5
    return torch.cat([nodes, rows, cols], dim=-1), mask


class GraphTokenizer(nn.Module):
    def __init__(self, num_entities: int, hidden_size: int):
        super().__init__()
        self.num_entities = num_entities
        self.proj = nn.Sequential(
            nn.Linear(NODE_FEATURES + 2 * len(RELATIONS) * num_entities, hidden_size),
            nn.GELU(),
            nn.Linear(hidden_size, hidden_size),
        )
        self.slot = nn.Embedding(num_entities, hidden_size)  # the roster order is fixed per dataset

    def forward(self, vec: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        feats, mask = entity_features(vec.float(), self.num_entities)
        tokens = self.proj(feats) + self.slot.weight[None]
        return tokens, mask
