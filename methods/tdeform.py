"""TDeform baseline (3D-CODED-style template deformation, Groueix et al., ECCV 2018).

Shared LSA-Conv encoder → z (64); decoder = one MLP with mid skip (GELU) applied to every point:
* ``base: template`` (the paper's wording, default): input [template xyz (3, metres), z] → offset;
  output = normalised template + offset, i.e. (T − μ)/σ + MLP([T, z]).
* ``base: mean_direct`` (the reference code's ``PaiAutoMLP``): input [training-mean xyz (3,
  metres), z] → the normalised position directly (no residual).
67 inputs; depth fixed per family (face 6, body 8), width solved for the budget (reference: D6
W260 = 375,183; D8 W270 = 549,453). Continuous in xyz space only: query points on the template
surface (``ctx.query_from_faces``: interpolated xyz, mean, std) give a denser output. The latent's
share of the first and skip layers is computed once per mesh.
"""
from __future__ import annotations

from typing import Sequence

import torch

from data_pipelines.errors import UserError

from .base import MeshMethod
from .blocks.encoder import DEFAULT_CHANNELS, MeshEncoder
from .blocks.mlp import GroupedMLP
from .budget import TDEFORM_DEPTH, decoder_target, resolve_target, solve_tdeform

BASES = ("template", "mean_direct")


class TDeform(MeshMethod):
    continuous = True
    method_name = "tdeform"

    def __init__(self, context, name: str | None = None, family: str | None = None, latent: int = 64, base: str = "template", depth: int | None = None,
                 width: int | None = None, budget: int | None = None, budget_scale: float = 1.0,
                 count: str = "decoder", activation: str = "gelu",
                 encoder_channels: Sequence[int] = DEFAULT_CHANNELS):
        super().__init__(context, name, family)
        if base not in BASES:
            raise UserError(f"method.base: unknown value {base!r} (expected one of {BASES})")
        self.base = base
        self.depth = int(depth) if depth is not None else TDEFORM_DEPTH.get(self.family, 6)
        if width is None:
            target = decoder_target(resolve_target(self.family, budget, budget_scale), count,
                                    context.level_sizes, latent, encoder_channels, self.method_name)
            self.budget_target = target
            if target is None:
                width = 260
            else:   # a configured depth stays fixed; the family default may move on small budgets
                self.depth, width = solve_tdeform(target, self.depth, latent, depth_free=depth is None)
        self.width = int(width)
        self.encoder = MeshEncoder(context, latent, encoder_channels)
        self.mlp = GroupedMLP(1, 3 + latent, self.depth, self.width, 3, activation)
        q = context.template_query()
        inp, off = self._inputs(q)
        self.register_buffer("inp_template", inp, persistent=False)
        self.register_buffer("base_template", off, persistent=False)

    def _inputs(self, q: dict) -> tuple[torch.Tensor, torch.Tensor]:
        for k in ("xyz", "mean", "std"):
            if k not in q:
                raise UserError(f"tdeform: a query needs '{k}' (use TemplateContext.query_from_faces)")
        xyz, mean, std = (torch.as_tensor(q[k]).float() for k in ("xyz", "mean", "std"))
        if self.base == "template":
            return xyz, (xyz - mean) / std
        return mean, torch.zeros_like(mean)

    def decoder_modules(self):
        return [self.mlp]

    def encode(self, batch: dict) -> torch.Tensor:
        return self.encoder(self.check_x(batch))

    def decode(self, code: torch.Tensor, query: dict | None = None) -> torch.Tensor:
        if query is None:
            inp, base = self.inp_template, self.base_template
        else:
            inp, base = self._inputs(query)
        B, Q = code.shape[0], inp.shape[0]
        y = self.mlp([inp[None, None], code[None, :, None, :]])      # (1, B*Q, 3)
        return y.reshape(B, Q, 3) + base[None]
