"""SIS, global variant for reconstruction (paper §III-B, Eq. 4).

x (B,V,3) → LSA-Conv mesh encoder → z (64); then one SIS decoder per part:
    v(θ̂, φ̂) = MLP_p([z, γ(θ̂, φ̂)])      (Eq. 4; γ = Eq. 3, 40 features; θ̂, φ̂ = Eq. 2)
Each decoder is an MLP with mid skip (D_p hidden layers of width W_p, GELU). Part outputs are written
back to the part's template rows; any sphere points of a part can be queried, which gives a mesh at
any resolution (``decode(z, ctx.query_from_sphere(...))`` or ``ctx.query_from_faces(...)``).

Parts of equal (D, W) share one ``GroupedMLP`` (stacked weights, ``torch.bmm``); the latent's
contribution to the first and the skip layer is computed once per mesh, the Fourier code's once per
query point (identical to the plain MLP on the concatenation, just factored).

Widths: ``widths``/``depths`` lists (one entry per part) or, when absent, the budget solver
(``methods.budget.solve_sis``: face = head D5 + smaller parts D3 at 80/256 width — the reference
code's COMA 256/80 = 377,289; body = 6 parts one width, 4 at D5 (head, torso, the larger mirror
pair) + 2 at D4 — the paper's W131 = 547,074). Reference-code differences: Fourier scale 2π (``fourier_scale: 2pi``); DFAUST with 10 parts
at W101 (``dataset.parts``).
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from data_pipelines.errors import UserError

from .base import MeshMethod
from .blocks.encoder import DEFAULT_CHANNELS, MeshEncoder
from .blocks.fourier import fourier_scale as _scale, sphere_code
from .blocks.mlp import GroupedMLP
from .blocks.parts import PartIndex
from .budget import N_FOURIER, decoder_target, resolve_target, solve_sis


def group_parts(depths: Sequence[int], widths: Sequence[int]) -> list[list[int]]:
    """Parts with equal (depth, width), in order of first appearance."""
    groups: dict[tuple, list[int]] = {}
    for p, key in enumerate(zip(depths, widths)):
        groups.setdefault(tuple(key), []).append(p)
    return list(groups.values())


def check_part_list(name: str, values, n_parts: int, method: str) -> list | None:
    if values is None:
        return None
    values = list(values)
    if len(values) != n_parts:
        raise UserError(f"method.{name}: {len(values)} entries but the dataset's template has "
                        f"{n_parts} parts ({method})")
    return values


def resolve_sis_widths(context, family: str, method: str, depths, widths, width, width_ratios, budget,
                       budget_scale, count, latent, encoder_channels=DEFAULT_CHANNELS, n_fourier: int = N_FOURIER):
    """(depths, widths, decoder target) per part from config lists or the budget solver (its layout
    picks the deep parts by the data's part names, ``context.part_names``, where it has them)."""
    names = getattr(context, "part_names", None)
    P = context.n_parts
    depths = check_part_list("depths", depths, P, method)
    widths = check_part_list("widths", widths, P, method)
    width_ratios = check_part_list("width_ratios", width_ratios, P, method)
    target = None
    if widths is None:
        if width is None:
            target = decoder_target(resolve_target(family, budget, budget_scale), count,
                                    context.level_sizes, latent, encoder_channels, method)
        depths, widths = solve_sis(context.part_sizes, family, target, latent, depths,
                                   width_ratios, width, names, n_fourier)
    elif depths is None:
        depths = solve_sis(context.part_sizes, family, None, latent, part_names=names)[0]
    return [int(d) for d in depths], [int(w) for w in widths], target


class SIS(MeshMethod):
    continuous = True
    method_name = "sis"

    def __init__(self, context, name: str | None = None, family: str | None = None, latent: int = 64, n_freqs: int = 10, fourier_scale: str = "pi",
                 depths: Sequence[int] | None = None, widths: Sequence[int] | None = None,
                 width: int | None = None, width_ratios: Sequence[float] | None = None,
                 budget: int | None = None, budget_scale: float = 1.0, count: str = "decoder",
                 activation: str = "gelu", encoder_channels: Sequence[int] = DEFAULT_CHANNELS):
        super().__init__(context, name, family)
        self.depths, self.widths, self.budget_target = resolve_sis_widths(
            context, self.family, self.method_name, depths, widths, width, width_ratios, budget, budget_scale,
            count, latent, encoder_channels, 4 * n_freqs)
        self.n_freqs, self.scale, self.latent = n_freqs, _scale(fourier_scale), latent
        self.encoder = MeshEncoder(context, latent, encoder_channels)
        self.groups = group_parts(self.depths, self.widths)
        self.decoders = nn.ModuleList(
            GroupedMLP(len(g), latent + 4 * n_freqs, self.depths[g[0]], self.widths[g[0]], 3, activation)
            for g in self.groups)
        self.template_index = PartIndex(context.part, self.groups)
        self.register_buffer("gamma_template", sphere_code(context.sphere, n_freqs, self.scale),
                             persistent=False)

    def decoder_modules(self):
        return [self.decoders]

    def encode(self, batch: dict) -> torch.Tensor:
        return self.encoder(self.check_x(batch))

    def decode(self, code: torch.Tensor, query: dict | None = None) -> torch.Tensor:
        z = code
        if query is None:
            gamma, index = self.gamma_template, self.template_index
        else:
            if "sphere" not in query or "part" not in query:
                raise UserError("sis: a query needs 'sphere' (Q,3) and 'part' (Q,)")
            gamma = sphere_code(torch.as_tensor(query["sphere"]), self.n_freqs, self.scale).to(z.device)
            index = PartIndex(torch.as_tensor(query["part"]).cpu(), self.groups)
        B = z.shape[0]
        outs = []
        for g, mlp in enumerate(self.decoders):
            gg = index.gather(g, gamma, 0)                         # (G, n, 40)
            G, n = gg.shape[:2]
            zp = z[None, :, None, :].expand(G, B, 1, z.shape[1])   # (G, B, 1, 64)
            y = mlp([zp, gg[:, None]])                             # (G, B*n, 3)
            outs.append(y.reshape(G, B, n, 3).permute(1, 0, 2, 3).reshape(B, G * n, 3))
        return index.scatter(outs)
