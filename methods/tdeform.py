"""TDeform baseline (3D-CODED-style template deformation, Groueix et al., ECCV 2018).

Shared LSA-Conv encoder → z (64); decoder = one MLP with mid skip (GELU) applied to every point:
* ``base: template`` (the paper's wording, default): input [template xyz (3), z] → offset;
  output = normalised template + offset, i.e. (T − μ)/σ + MLP([T, z]).
* ``base: mean_direct`` (the reference code's ``PaiAutoMLP``): input [training-mean xyz (3), z] →
  the normalised position directly (no residual).
* ``input_scale: unit`` (default): the xyz input is centred on the template's centroid and divided
  by its RMS radius (one fixed similarity transform, so continuity in xyz is unchanged; 3D-CODED
  likewise centres its template, whose size is O(1) m for bodies). ``metres``: raw metres, as the
  reference code — on a face (±0.1 m) the xyz input is then ~100× weaker than z at initialisation
  and the decoder barely separates vertices (measured: no progress in 1,000 overfitting steps on
  the 540-vertex test face, while ``unit`` fits it; tests/test_methods_tdeform.py).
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
INPUT_SCALES = ("unit", "metres")


class TDeform(MeshMethod):
    continuous = True
    method_name = "tdeform"

    def __init__(self, context, name: str | None = None, family: str | None = None, latent: int = 64, base: str = "template", depth: int | None = None,
                 width: int | None = None, budget: int | None = None, budget_scale: float = 1.0,
                 count: str = "decoder", activation: str = "gelu", input_scale: str = "unit",
                 encoder_channels: Sequence[int] = DEFAULT_CHANNELS):
        super().__init__(context, name, family)
        if base not in BASES:
            raise UserError(f"method.base: unknown value {base!r} (expected one of {BASES})")
        self.base = base
        if input_scale not in INPUT_SCALES:
            raise UserError(f"method.input_scale: unknown value {input_scale!r} (expected one of {INPUT_SCALES})")
        self.input_scale = input_scale
        T = context.xyz.double()
        centre = T.mean(0)
        radius = float((T - centre).norm(dim=1).pow(2).mean().sqrt()) or 1.0
        if input_scale == "metres":
            centre, radius = torch.zeros(3, dtype=torch.float64), 1.0
        self.register_buffer("in_centre", centre.float(), persistent=False)
        self.in_radius = radius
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
        scale = lambda p: (p - self.in_centre.to(p.device)) / self.in_radius
        if self.base == "template":
            return scale(xyz), (xyz - mean) / std
        return scale(mean), torch.zeros_like(mean)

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
