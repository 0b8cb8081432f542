"""SIS, local variant for super-resolution (paper §III-C, Eqs. 5–7).

Per part p, a SIS *encoder* maps every sampled input point to a local feature (Eq. 5):
    z_k = E_p([γ(θ̂_k, φ̂_k), f1(xyz_k)]) ∈ R^64,   f1 = Linear(3 → 40) shared by all parts.
A query q (any point on the part's sphere) lies in the spherical triangle (1, 2, 3) of the samples'
hull with barycentric weights λ; ẑ = Σ_k λ_k z_k and the fused feature is (Eq. 6)
    fusion ``paper``: z = ẑ ⊕ (ẑ − z1) ⊕ (ẑ − z2) ⊕ (ẑ − z3) ⊕ λ          (64·4 + 3 = 259)
    fusion ``none``:  z = ẑ                     (the paper's ablation SIS_w/o, 64)
    fusion ``mixer``: the reference code's learned variant (reference_code.md §4.2): weights
        α = softmax((W_α g + b_α)/τ), τ = 0.01 + 0.09·sigmoid(w_τ·g + b_τ), over 32 shared 4×4
        bases (identity init), g = [γ(q), γ(p_k) − γ(q) (k = 1..3), λ] (163), applied to
        F = [ẑ, z1 − ẑ, z2 − ẑ, z3 − ẑ] per channel: out[c, t] = Σ_k F[k, c]·M[k, t] (256);
        λ is not concatenated, as in the reference code.
and the per-part *decoder* maps [z, γ(q)] → xyz (Eq. 7).

Widths: by default the per-part layout the budget solver gives ``sis`` (so ``sis_local`` and
``sis_wo_fusion`` share widths and only the fusion differs); encoder layout = decoder layout unless
``enc_depths``/``enc_widths`` are set. ``match_budget=true`` re-solves the decoder widths to the
parameter count of the decoder with fusion ``match_fusion`` at those widths instead: the budget-matched
ablation (``method=sis_wo_fusion_matched``, matched to the variant's SIS local: ``paper`` fusion in
the paper variant, the code's ``mixer`` in the reference one). The reference code instead uses head enc D6/dec D8 W256, eyes
enc D3/dec D4 W128, predicts raw metres, and has no ``none`` ablation. Parts of equal shape are
batched with ``torch.bmm``; triangles are gathered with index tensors.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from data_pipelines.errors import UserError

from .base import MeshMethod, query_sr, sr_tensors
from .blocks.fourier import fourier_scale as _scale, sphere_code
from .blocks.mlp import GroupedMLP
from .blocks.parts import PartIndex
from .budget import reference_sr_layout, sis_local_dims, sis_local_params, solve_sis_local_matched
from .sis import check_part_list, group_parts, resolve_sis_widths

FUSIONS = ("paper", "none", "mixer")


class SISLocal(MeshMethod):
    continuous = True
    method_name = "sis_local"
    tasks = ("super_resolution",)

    def __init__(self, context, name: str | None = None, family: str | None = None, fusion: str = "paper", feat: int = 64, n_freqs: int = 10,
                 fourier_scale: str = "pi", depths: Sequence[int] | None = None,
                 widths: Sequence[int] | None = None, width: int | None = None,
                 width_ratios: Sequence[float] | None = None,
                 enc_depths: Sequence[int] | None = None, enc_widths: Sequence[int] | None = None,
                 budget: int | None = None, budget_scale: float = 1.0, count: str = "decoder",
                 activation: str = "gelu", n_bases: int = 32, match_budget: bool = False,
                 layout: str = "paper", match_fusion: str = "paper"):
        super().__init__(context, name, family)
        if fusion not in FUSIONS:
            raise UserError(f"method.fusion: unknown value {fusion!r} (expected one of {FUSIONS})")
        if fusion == "none" and not name:
            self.method_name = "sis_wo_fusion"
        self.fusion, self.feat, self.n_freqs, self.scale = fusion, feat, n_freqs, _scale(fourier_scale)
        # widths follow the budget solved for ``sis`` (target reported as None: not a Table I method)
        self.depths, self.widths, _ = resolve_sis_widths(
            context, self.family, self.method_name, depths, widths, width, width_ratios, budget, budget_scale,
            count, 64, n_fourier=4 * n_freqs)   # same solve as sis (incl. params.count=total: sis's decoder share)
        P = context.n_parts
        if layout == "reference":
            # the reference code's own encoder/decoder layout (variant=reference), scaled to the paper
            # SIS local's decoder count at this budget; explicit depths/widths/enc_* still win
            target = sis_local_params(self.depths, self.widths, self.depths, self.widths, "paper", feat,
                                      4 * n_freqs, n_bases)[0]
            # solved for the code's mixer, so that sis_wo_fusion shares sis_local's widths as in the paper variant
            ed, ew, dd, dw = reference_sr_layout(context.part_sizes, self.family, target, "mixer", feat,
                                                 getattr(context, "part_names", None), 4 * n_freqs, n_bases)
            enc_depths, enc_widths = enc_depths or ed, enc_widths or ew
            if widths is None and width is None:
                self.depths, self.widths = list(depths or dd), dw
        elif layout != "paper":
            raise UserError(f"method.layout: unknown value {layout!r} (expected paper or reference)")
        self.layout = layout
        self.enc_depths = check_part_list("enc_depths", enc_depths, P, self.method_name) or list(self.depths)
        self.enc_widths = check_part_list("enc_widths", enc_widths, P, self.method_name) or list(self.widths)
        if match_fusion not in FUSIONS:
            raise UserError(f"method.match_fusion: unknown value {match_fusion!r} (expected one of {FUSIONS})")
        if match_budget and fusion != match_fusion:
            # budget-matched ablation: decoder widths re-solved to the count of the decoder with fusion
            # match_fusion at these widths (the variant's SIS local; encoders unchanged)
            self.widths, self.budget_target = solve_sis_local_matched(self.depths, self.widths, fusion, match_fusion,
                                                                      feat, 4 * n_freqs, n_bases)
        nf = 4 * n_freqs
        self.f1 = nn.Linear(3, nf)
        self.enc_groups = group_parts(self.enc_depths, self.enc_widths)
        self.encoders = nn.ModuleList(
            GroupedMLP(len(g), 2 * nf, self.enc_depths[g[0]], self.enc_widths[g[0]], feat, activation)
            for g in self.enc_groups)
        self.dec_groups = group_parts(self.depths, self.widths)
        self.dec_in = sis_local_dims(fusion, feat) + nf
        self.decoders = nn.ModuleList(
            GroupedMLP(len(g), self.dec_in, self.depths[g[0]], self.widths[g[0]], 3, activation)
            for g in self.dec_groups)
        if fusion == "mixer":
            geo = 4 * nf + 3
            self.mix_w = nn.ParameterList()
            self.mix_b = nn.ParameterList()
            self.tmp_w = nn.ParameterList()
            self.tmp_b = nn.ParameterList()
            bound = 1.0 / math.sqrt(geo)
            for g in self.dec_groups:
                G = len(g)
                self.mix_w.append(nn.Parameter(torch.empty(G, geo, n_bases).uniform_(-bound, bound)))
                self.mix_b.append(nn.Parameter(torch.empty(G, 1, n_bases).uniform_(-bound, bound)))
                self.tmp_w.append(nn.Parameter(torch.empty(G, geo, 1).uniform_(-bound, bound)))
                self.tmp_b.append(nn.Parameter(torch.empty(G, 1, 1).uniform_(-bound, bound)))
            self.bases = nn.Parameter(torch.eye(4).repeat(n_bases, 1, 1))
        self.register_buffer("sphere", context.sphere.clone(), persistent=False)   # float64
        self.register_buffer("part", context.part.clone(), persistent=False)
        self._sample_index: dict = {}
        self._query_index: dict = {}

    def decoder_modules(self):
        mods = [self.decoders]
        if self.fusion == "mixer":
            mods += [self.mix_w, self.mix_b, self.tmp_w, self.tmp_b]
            mods.append(_ParamHolder(self.bases))
        return mods

    # -- encoder (Eq. 5) -------------------------------------------------------------------------
    def _samples_index(self, offsets: torch.Tensor) -> PartIndex:
        key = tuple(offsets.tolist())
        if key not in self._sample_index:
            P = self.context.n_parts
            if len(key) != P + 1 or key[0] != 0 or any(b < a for a, b in zip(key, key[1:])):
                raise UserError(f"{self.method_name}: sr.part_offsets {list(key)} do not describe the "
                                f"template's {P} parts")
            counts = torch.tensor(key[1:]) - torch.tensor(key[:-1])  # (CPU; PartIndex moves per device)
            part_of = torch.repeat_interleave(torch.arange(P), counts)
            self._sample_index[key] = PartIndex(part_of, self.enc_groups)
        return self._sample_index[key]

    def encode(self, batch: dict) -> dict:
        sr = sr_tensors(batch, self.method_name)
        ids = sr["sample_ids"]
        if ids.numel() and (ids.min() < 0 or ids.max() >= self.context.n_vertices):
            raise UserError(f"{self.method_name}: sr.sample_ids outside the template")
        B, S = ids.shape
        index = self._samples_index(sr["part_offsets"])
        ids = ids.to(self.sphere.device)
        gamma_s = sphere_code(self.sphere[ids], self.n_freqs, self.scale)           # (B,S,40)
        inp = torch.cat([gamma_s, self.f1(sr["points_xyz"].to(gamma_s.device))], dim=-1)
        outs = []
        for g, mlp in enumerate(self.encoders):
            x = index.gather(g, inp, 1)                              # (B, G, n, 80)
            G, n = x.shape[1:3]
            y = mlp(x.permute(1, 0, 2, 3).reshape(G, B * n, -1))    # (G, B*n, 64)
            outs.append(y.reshape(G, B, n, -1).permute(1, 0, 2, 3).reshape(B, G * n, -1))
        z = index.scatter(outs)                                      # (B, S, 64)
        return {"z": z, "gamma_s": gamma_s, "sr": sr}

    # -- fusion (Eq. 6) + decoder (Eq. 7) --------------------------------------------------------
    def decode(self, code: dict, query: dict | None = None) -> torch.Tensor:
        z, sr = code["z"], code["sr"]
        if query is None:
            qids = sr["query_ids"].to(self.part.device)
            if qids.numel() and qids.min() < 0:
                raise UserError(f"{self.method_name}: sr.query_ids are −1 (free directions): pass the "
                                "query's 'part' and 'sphere' to decode()")
            part, sphere, tri, bary = self.part[qids], self.sphere[qids], sr["tri"], sr["bary"]
        else:
            for k in ("sphere", "part"):
                if k not in query:
                    raise UserError(f"{self.method_name}: a query needs '{k}'")
            part, sphere = torch.as_tensor(query["part"]).long(), torch.as_tensor(query["sphere"])
            tri, bary = query_sr(query, self.method_name)
        B, S, C = z.shape
        Q = part.shape[0]
        tri, bary, part = tri.to(z.device), bary.to(z.device), part.to(z.device)
        if tri.shape != (B, Q, 3) or bary.shape != (B, Q, 3):
            raise UserError(f"{self.method_name}: tri/bary must be (B,Q,3) = ({B},{Q},3), got "
                            f"{tuple(tri.shape)}/{tuple(bary.shape)}")
        if tri.numel() and (tri.min() < 0 or tri.max() >= S):
            raise UserError(f"{self.method_name}: sr.tri indices outside the {S} samples")
        flat = (tri + torch.arange(B, device=tri.device)[:, None, None] * S).reshape(-1)
        zk = z.reshape(B * S, C).index_select(0, flat).reshape(B, Q, 3, C)
        lam = bary.to(z.dtype)
        zhat = (lam[..., None] * zk).sum(2)                          # ẑ = Σ λ_k z_k
        gamma_q = sphere_code(sphere, self.n_freqs, self.scale).to(z.device)    # (Q, 40)
        if self.fusion == "paper":
            fused = torch.cat([zhat, (zhat[:, :, None] - zk).reshape(B, Q, 3 * C), lam], dim=-1)
        elif self.fusion == "none":
            fused = zhat
        else:
            gs = code["gamma_s"]
            gk = gs.reshape(B * S, -1).index_select(0, flat).reshape(B, Q, 3, -1)
            geo = torch.cat([gamma_q.expand(B, Q, -1),
                             (gk - gamma_q[None, :, None]).reshape(B, Q, -1), lam], dim=-1)
            stack = torch.cat([zhat[:, :, None], zk - zhat[:, :, None]], dim=2)  # (B,Q,4,C)
        key = part.cpu().numpy().tobytes()
        index = self._query_index.get(key)
        if index is None:
            index = PartIndex(part.cpu(), self.dec_groups)
            if len(self._query_index) < 8:
                self._query_index[key] = index
        outs = []
        for g, mlp in enumerate(self.decoders):
            gq = index.gather(g, gamma_q, 0)                          # (G, n, 40)
            G, n = gq.shape[:2]
            if self.fusion == "mixer":
                geo_g = index.gather(g, geo, 1).permute(1, 0, 2, 3).reshape(G, B * n, -1)
                tau = 0.01 + 0.09 * torch.sigmoid(torch.baddbmm(self.tmp_b[g], geo_g, self.tmp_w[g]))
                alpha = F.softmax(torch.baddbmm(self.mix_b[g], geo_g, self.mix_w[g]) / tau, dim=-1)
                m = (alpha @ self.bases.reshape(self.bases.shape[0], 16)).reshape(G, B * n, 4, 4)
                st = index.gather(g, stack, 1).permute(1, 0, 2, 3, 4).reshape(G, B * n, 4, C)
                fg = torch.einsum("gnkc,gnkt->gnct", st, m).reshape(G, B, n, 4 * C)
            else:
                fg = index.gather(g, fused, 1).permute(1, 0, 2, 3)    # (G, B, n, d)
            y = mlp([fg, gq[:, None]])
            outs.append(y.reshape(G, B, n, 3).permute(1, 0, 2, 3).reshape(B, G * n, 3))
        return index.scatter(outs)


class _ParamHolder(nn.Module):
    """Wraps a shared parameter so ``decoder_modules`` can list it."""

    def __init__(self, p: nn.Parameter):
        super().__init__()
        self._p = [p]

    def parameters(self, recurse: bool = True):
        return iter(self._p)
