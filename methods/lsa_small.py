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

from .blocks.encoder import DEFAULT_CHANNELS
from .blocks.lsa_conv import LSASmallConv
from .budget import LSA_BASE, lsa_small_decoder_params
from .conv_autoencoder import ConvAutoencoder


class LSASmall(ConvAutoencoder):
    method_name = "lsa_small"

    def __init__(self, context, name: str | None = None, family: str | None = None, latent: int = 64, channels: Sequence[int] | None = None,
                 budget: int | None = None, budget_scale: float = 1.0, count: str = "decoder",
                 encoder_channels: Sequence[int] = DEFAULT_CHANNELS):
        super().__init__(context, name, family)
        base = LSA_BASE.get(self.family, LSA_BASE["face"])
        nbrs = context.neighbours
        self.build(
            context, channels, base, lambda ch: lsa_small_decoder_params(context.level_sizes, ch, latent),
            lambda l, ci, co, last: LSASmallConv(ci, co, nbrs[l], "identity" if last else "elu"),
            True, latent, budget, budget_scale, count, encoder_channels)
