"""Conv decoder skeleton shared by LSA-small and FeaStNet (reference_code.md §5 ``PaiAutoencoder2``).

z (64) → Linear → coarsest level (n_L (+1 dummy) × c0) → for each finer level: U up-sampling, conv
(c_i → c_{i+1}), ELU → a final conv at full resolution to 3 channels (identity activation).
Channels [c0, c1, …, c_L, 3]; COMA's LSA list is [128, 64, 32, 32, 16, 3]. For templates with
L < 4 poolings, ``decoder_channels`` keeps c0, the *last* L middle channels (mirroring the
encoder, which keeps its first ones) and the output 3.
"""
from __future__ import annotations

from typing import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from .pooling import Resample


def decoder_channels(n_levels: int, channels: Sequence[int]) -> list[int]:
    steps = n_levels - 1
    mid = list(channels[1:-1])
    if steps > len(mid):
        raise ValueError(f"decoder channels {list(channels)} too short for {steps} up-samplings")
    return [channels[0]] + mid[len(mid) - steps:] + [channels[-1]]


class ConvDecoder(nn.Module):
    """Generic up-sampling conv decoder. ``make_conv(level, c_in, c_out, last)`` builds a conv
    acting on (B, n_level(+1), C) features; ``dummy`` says whether levels carry a dummy row."""

    def __init__(self, context, channels: Sequence[int], make_conv: Callable, latent: int = 64,
                 dummy: bool = True):
        super().__init__()
        sizes = context.level_sizes
        ch = decoder_channels(len(sizes), channels)
        self.channels = ch
        self.dummy = dummy
        self.n_last = sizes[-1]
        L = len(sizes) - 1
        self.fc = nn.Linear(latent, (self.n_last + int(dummy)) * ch[0])
        self.ups = nn.ModuleList(Resample(*context.up[L - 1 - i]) for i in range(L))
        convs = [make_conv(L - 1 - i, ch[i], ch[i + 1], False) for i in range(L)]
        convs.append(make_conv(0, ch[L], ch[L + 1], True))
        self.convs = nn.ModuleList(convs)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        h = self.fc(z).reshape(z.shape[0], self.n_last + int(self.dummy), self.channels[0])
        for up, conv in zip(self.ups, self.convs[:-1]):
            h = conv(up(h))
        h = self.convs[-1](h)
        return h[:, : h.shape[1] - int(self.dummy)]
