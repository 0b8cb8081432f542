"""What the two fixed-resolution mesh-convolution baselines (LSA-small, FeaStNet) share.

Both are the reference code's ``PaiAutoencoder2`` skeleton (reference_code.md §5): the shared
LSA-Conv encoder → z, then ``blocks.decoder.ConvDecoder`` with a method-specific conv per level.
They differ only in that conv and in how their channel list is counted, so a subclass supplies
``make_conv`` and the count function; encode/decode and budget resolution live here once.
"""
from __future__ import annotations

from typing import Callable, Sequence

import torch
from torch import nn

from data_pipelines.errors import UserError

from .base import MeshMethod
from .blocks.decoder import ConvDecoder, decoder_channels
from .blocks.encoder import MeshEncoder
from .budget import decoder_target, resolve_target, solve_channels


def template_rows(name: str, query: dict | None) -> torch.Tensor | None:
    """Non-continuous methods accept only template-vertex queries ({'ids': (Q,)})."""
    if query is None:
        return None
    if "ids" not in query:
        raise UserError(f"{name} is not continuous: it can only be decoded at template vertices "
                        "(query with 'ids')")
    return torch.as_tensor(query["ids"]).long()


def resolve_channels(context, family, method, channels, base, count_fn, budget, budget_scale, count, latent,
                     encoder_channels):
    """Explicit ``channels``, or the base list with its free width solved for the budget."""
    if channels is not None:
        return [int(c) for c in channels], None
    target = decoder_target(resolve_target(family, budget, budget_scale), count,
                            context.level_sizes, latent, encoder_channels, method)
    base = decoder_channels(len(context.level_sizes), base)   # the channels this hierarchy uses
    if target is None:
        return list(base), None
    return solve_channels(method, count_fn, base, target), target


class ConvAutoencoder(MeshMethod):
    """Encoder + up-sampling conv decoder; outputs exist only at the template's vertices."""

    continuous = False

    def build(self, context, channels: Sequence[int] | None, base: Sequence[int],
              count_fn: Callable[[Sequence[int]], int], make_conv: Callable[[int, int, int, bool], nn.Module],
              dummy: bool, latent: int, budget, budget_scale: float, count: str,
              encoder_channels: Sequence[int]) -> None:
        """Resolve the channel list (budget solver) and build encoder and decoder."""
        self.channels, self.budget_target = resolve_channels(
            context, self.family, self.method_name, channels, base, count_fn, budget, budget_scale, count,
            latent, encoder_channels)
        self.encoder = MeshEncoder(context, latent, encoder_channels)
        self.decoder = ConvDecoder(context, self.channels, make_conv, latent, dummy=dummy)

    def decoder_modules(self):
        return [self.decoder]

    def encode(self, batch: dict) -> torch.Tensor:
        return self.encoder(self.check_x(batch))

    def decode(self, code: torch.Tensor, query: dict | None = None) -> torch.Tensor:
        out = self.decoder(code)
        rows = template_rows(self.method_name, query)
        return out if rows is None else out[:, rows]
