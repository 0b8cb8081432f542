"""FeaStNet baseline (Verma et al., CVPR 2018), in the SIS paper's decoder skeleton.

Shared LSA-Conv encoder → z (64); decoder = Linear(64 → n_L·c0) → per finer level U up-sampling +
``torch_geometric.nn.FeaStConv``'s layer (heads 9, translation-invariant attention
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


def neighbour_table(edges: torch.Tensor, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(2, E) directed edges (source, target) → (n, K) source ids per target, slot 0 = the node
    itself (PyG's self loop; edges that already are self loops are dropped, as PyG does), padded with
    the node's own id, and the (n, K) float mask of valid slots."""
    src, dst = edges[0].long(), edges[1].long()
    keep = src != dst
    src, dst = src[keep], dst[keep]
    order = torch.argsort(dst * n + src)                  # sorted by target (then source)
    src, dst = src[order], dst[order]
    deg = torch.bincount(dst, minlength=n)
    K = int(deg.max()) + 1 if len(dst) else 1
    start = torch.cumsum(deg, 0) - deg
    slot = torch.arange(len(dst)) - start[dst] + 1
    table = torch.arange(n)[:, None].repeat(1, K)
    table[dst, slot] = src
    mask = torch.zeros(n, K)
    mask[:, 0] = 1
    mask[dst, slot] = 1
    return table, mask


class FeaStLayer(nn.Module):
    """FeaStConv on one hierarchy level (PyG's ``FeaStConv`` parameters and function), batched.
    x: (B, N, C_in) → (B, N, C_out).

    PyG evaluates y_i = b + mean_{j ∈ N(i) ∪ {i}} Σ_h q_ijh W_h x_j edge by edge (a Linear(C_in →
    H·C_out) on every edge). Since the sum is linear in x_j, the same y is computed here per
    vertex (issue 12): q_ijh = softmax_h(u_h·x_j − u_h·x_i + c_h) from a per-vertex projection u·x,
    z_ih = mean_j q_ijh x_j (a padded K-slot neighbour table, one small bmm per vertex), then
    y_i = b + Σ_h W_h z_ih — one GEMM of (B·N, H·C_in) @ (H·C_in, C_out) instead of one per edge
    (for H·C_out < C_in, e.g. the 3-channel output layer, W_h x_j is formed per vertex first).
    Equal to ``torch_geometric.nn.FeaStConv`` within round-off (tests/test_methods_feastnet.py)."""

    def __init__(self, c_in: int, c_out: int, edges: torch.Tensor, n: int, heads: int, last: bool):
        super().__init__()
        self.conv = FeaStConv(c_in, c_out, heads=heads, add_self_loops=True)
        self.register_buffer("edges", edges.long(), persistent=False)
        table, mask = neighbour_table(edges, n)
        self.register_buffer("nbr", table, persistent=False)
        self.register_buffer("mask", mask, persistent=False)
        self.register_buffer("deg", mask.sum(1), persistent=False)          # integers: exact in any dtype
        self.n, self.last, self.heads, self.c_in, self.c_out = n, last, heads, c_in, c_out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, c = x.shape
        H, K = self.heads, self.nbr.shape[1]
        conv = self.conv
        ux = x @ conv.u.weight.t().to(x.dtype)                                  # (B, N, H)
        flat = self.nbr.reshape(-1)
        logits = ux.index_select(1, flat).reshape(b, n, K, H) - ux[:, :, None] + conv.c.to(ux.dtype)
        q = torch.softmax(logits, dim=-1) * (self.mask.to(ux.dtype) / self.deg.to(ux.dtype)[:, None])[None, :, :, None]
        if H * self.c_out < c:       # narrow output (the last layer): project to the heads per vertex, then mix
            xw = (x @ conv.lin.weight.t().to(x.dtype)).index_select(1, flat).reshape(b * n, K * H, self.c_out)
            y = torch.bmm(q.reshape(b * n, 1, K * H), xw).reshape(b, n, self.c_out) + conv.bias.to(xw.dtype)
        else:
            xj = x.index_select(1, flat).reshape(b * n, K, c)                   # (B·N, K, C_in)
            z = torch.bmm(q.reshape(b * n, K, H).transpose(1, 2), xj)           # (B·N, H, C_in)
            w = conv.lin.weight.reshape(H, self.c_out, c).permute(0, 2, 1).reshape(H * c, self.c_out)
            y = torch.addmm(conv.bias.to(z.dtype), z.reshape(b * n, H * c), w.to(z.dtype)).reshape(b, n, -1)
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
