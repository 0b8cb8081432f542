"""LSA-small baseline (Gao et al., AAAI 2021, as configured in the SIS paper's Table I).

Autoencoder: the shared LSA-Conv encoder → z (64); decoder = Linear(64 → (n_L+1)·c0) → for each
finer level U up-sampling + LSA-small conv (per-vertex K×K mixing A_n = Σ_s c_{n,s} B_s over 8
shared bases, ELU, Linear(9C → C′)), then a final LSA-small conv to 3 channels at full resolution.
Channels [128, 64, 32, 32, 16, 3] on COMA = 378,123 decoder parameters (reference_code.md §5);
the budget solver tunes c1 (``methods.budget``). Not continuous: outputs exist only at the
template's vertices. Reference-code difference: the dummy row of every conv input is zeroed here.
"""
from __future__ import annotations

from typing import Sequence

import torch

from data_pipelines.errors import UserError

from .base import MeshMethod
from .blocks.decoder import ConvDecoder, decoder_channels
from .blocks.encoder import DEFAULT_CHANNELS, MeshEncoder
from .blocks.lsa_conv import LSASmallConv
from .budget import LSA_BASE, decoder_target, lsa_small_decoder_params, resolve_target, solve_channels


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
    if channels is not None:
        return [int(c) for c in channels], None
    target = decoder_target(resolve_target(family, budget, budget_scale), count,
                            context.level_sizes, latent, encoder_channels, method)
    base = decoder_channels(len(context.level_sizes), base)   # the channels this hierarchy uses
    if target is None:
        return list(base), None
    return solve_channels(method, count_fn, base, target), target


class LSASmall(MeshMethod):
    continuous = False
    method_name = "lsa_small"

    def __init__(self, context, name: str | None = None, family: str | None = None, latent: int = 64, channels: Sequence[int] | None = None,
                 budget: int | None = None, budget_scale: float = 1.0, count: str = "decoder",
                 encoder_channels: Sequence[int] = DEFAULT_CHANNELS):
        super().__init__(context, name, family)
        base = LSA_BASE.get(self.family, LSA_BASE["face"])
        fn = lambda ch: lsa_small_decoder_params(context.level_sizes, ch, latent)
        self.channels, self.budget_target = resolve_channels(
            context, self.family, self.method_name, channels, base, fn, budget, budget_scale, count, latent,
            encoder_channels)
        self.encoder = MeshEncoder(context, latent, encoder_channels)
        nbrs = context.neighbours
        self.decoder = ConvDecoder(
            context, self.channels,
            lambda l, ci, co, last: LSASmallConv(ci, co, nbrs[l], "identity" if last else "elu"),
            latent, dummy=True)

    def decoder_modules(self):
        return [self.decoder]

    def encode(self, batch: dict) -> torch.Tensor:
        return self.encoder(self.check_x(batch))

    def decode(self, code: torch.Tensor, query: dict | None = None) -> torch.Tensor:
        out = self.decoder(code)
        rows = template_rows(self.method_name, query)
        return out if rows is None else out[:, rows]
