"""The LSA-Conv mesh encoder shared by every reconstruction method (SPEC §4, reference_code.md §3.1).

x (B, V, 3) → [LSA-Conv → D pooling] per level, channels [3, 16, 32, 64, 128] → flatten the
coarsest level with its dummy row ((n_L+1)·C_L) → Linear → latent z (64). ELU throughout.
COMA-sized levels (5023/1256/314/79/20) give 821,332 parameters (``encoder_params``).

Templates with fewer than 4 pooling steps (small templates stop before a level < 16 vertices)
use the first L+1 channels of the list.
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from .lsa_conv import LSAConv, lsa_conv_params
from .pooling import Resample

DEFAULT_CHANNELS = (3, 16, 32, 64, 128)


def encoder_channels(n_levels: int, channels: Sequence[int] = DEFAULT_CHANNELS) -> list[int]:
    """Channels for a hierarchy with ``n_levels`` levels (n_levels−1 poolings)."""
    steps = n_levels - 1
    if steps < 1:
        raise ValueError("the mesh hierarchy needs at least 2 levels")
    if steps + 1 > len(channels):
        raise ValueError(f"encoder channels {list(channels)} too short for {steps} poolings")
    return list(channels[: steps + 1])


def encoder_params(level_sizes: Sequence[int], latent: int = 64,
                   channels: Sequence[int] = DEFAULT_CHANNELS) -> int:
    ch = encoder_channels(len(level_sizes), channels)
    total = sum(lsa_conv_params(ch[i], ch[i + 1], level_sizes[i]) for i in range(len(ch) - 1))
    flat = (level_sizes[len(ch) - 1] + 1) * ch[-1]
    return total + flat * latent + latent


class MeshEncoder(nn.Module):
    """LSA-Conv encoder: (B, V, 3) normalised coordinates → (B, latent)."""

    def __init__(self, context, latent: int = 64, channels: Sequence[int] = DEFAULT_CHANNELS):
        super().__init__()
        sizes = context.level_sizes
        ch = encoder_channels(len(sizes), channels)
        self.channels = ch
        self.convs = nn.ModuleList(
            LSAConv(ch[i], ch[i + 1], context.neighbours[i]) for i in range(len(ch) - 1))
        self.pools = nn.ModuleList(Resample(*context.down[i]) for i in range(len(ch) - 1))
        self.n_last = sizes[len(ch) - 1]
        self.fc = nn.Linear((self.n_last + 1) * ch[-1], latent)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = torch.cat([x, x.new_zeros(x.shape[0], 1, x.shape[2])], dim=1)   # + dummy row
        for conv, pool in zip(self.convs, self.pools):
            h = pool(conv(h))
        return self.fc(h.reshape(h.shape[0], -1))
