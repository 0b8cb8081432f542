"""FeaStNet baseline (Verma et al., CVPR 2018), in the SIS paper's decoder skeleton.

Shared LSA-Conv encoder → z (64); decoder = Linear(64 → n_L·c0) → per finer level U up-sampling +
``torch_geometric.nn.FeaStConv`` (heads 9, translation-invariant attention
q_h ∝ exp(u_h·(x_j − x_i) + c_h) normalised over heads, mean over the 1-ring + self loop), ELU; a
final FeaStConv to 3 channels (identity). Each level's graph is its true 1-ring (from the level's
faces; from its neighbourhood lists when a level has no faces) with self loops added by PyG; the
batch is one block-diagonal graph. Reference-code differences: it gathers a fixed 9-slot
neighbourhood (first 8 neighbours by id) and sums instead of averaging, and its first Linear also
feeds a dummy row (not needed here: no padded gathers). Channels [128, c1, 64, 48, 32, 3] with c1
tuned by the budget solver (the reference's list has c1 = 88). Not continuous.
"""
from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn
from torch_geometric.nn import FeaStConv

from .blocks.encoder import DEFAULT_CHANNELS
from .budget import FEAST_BASE, FEAST_HEADS, feastnet_decoder_params
from .conv_autoencoder import ConvAutoencoder


class FeaStLayer(nn.Module):
    """FeaStConv on one hierarchy level, batched as a block-diagonal graph. x: (B, N, C)."""

    def __init__(self, c_in: int, c_out: int, edges: torch.Tensor, n: int, heads: int, last: bool):
        super().__init__()
        self.conv = FeaStConv(c_in, c_out, heads=heads, add_self_loops=True)
        self.register_buffer("edges", edges.long(), persistent=False)
        self.n, self.last = n, last
        self._cache: dict = {}

    def _batched_edges(self, b: int) -> torch.Tensor:
        key = (b, str(self.edges.device))
        if key not in self._cache:
            off = torch.arange(b, device=self.edges.device).repeat_interleave(self.edges.shape[1]) * self.n
            self._cache = {key: self.edges.repeat(1, b) + off}
        return self._cache[key]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b = x.shape[0]
        y = self.conv(x.reshape(b * self.n, -1), self._batched_edges(b)).reshape(b, self.n, -1)
        return y if self.last else F.elu(y)


class FeaStNet(ConvAutoencoder):
    method_name = "feastnet"

    def __init__(self, context, name: str | None = None, family: str | None = None, latent: int = 64, channels: Sequence[int] | None = None,
                 heads: int = FEAST_HEADS, budget: int | None = None, budget_scale: float = 1.0,
                 count: str = "decoder", encoder_channels: Sequence[int] = DEFAULT_CHANNELS):
        super().__init__(context, name, family)
        sizes, edges = context.level_sizes, context.level_edges
        self.build(
            context, channels, FEAST_BASE, lambda ch: feastnet_decoder_params(sizes, ch, latent, heads),
            lambda l, ci, co, last: FeaStLayer(ci, co, edges[l], sizes[l], heads, last),
            False, latent, budget, budget_scale, count, encoder_channels)
