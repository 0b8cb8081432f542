"""Training losses (paper Eqs. 8–10; SPEC §5).

L = L_rec + γ·L_lap, γ = 0.05, with
* L_rec = mean |x̂ − x| (L1) over vertices, coordinates and batch;
* ``laplacian: uniform_l1`` (paper, default): δ(x)_i = x_i − mean_{j∈N(i)} x_j (uniform Laplacian on
  the template's 1-ring), L_lap = mean |δ(x̂) − δ(x)| over vertices, coordinates and batch;
* ``combinatorial_l2`` (reference code, SR only): δ(x)_i = deg_i·x_i − Σ_{j∈N(i)} x_j and
  L_lap = mean over batch and vertices of ‖δ(x̂) − δ(x)‖₂ (per-vertex Euclidean norm);
* ``off``: L = L_rec (the reference code's reconstruction loss).
Both terms are means (the reference code's reduction, under which its 20·L1 + Lap equals
L1 + 0.05·Lap); Eq. 9 writes a sum, which would change γ's effect by ~3V. The Laplacian is
linear, so it is applied once to x̂ − x, via index_add over the directed edge list (no loop).
"""
from __future__ import annotations

import torch
from torch import nn

from data_pipelines.errors import UserError

LAPLACIANS = ("uniform_l1", "combinatorial_l2", "off")


def template_edges(faces, n_vertices: int) -> torch.Tensor:
    """(2, E) directed 1-ring edges (both directions, no duplicates) of a triangle mesh."""
    F = torch.as_tensor(faces).long().reshape(-1, 3)
    e = torch.cat([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e = torch.cat([e, e.flip(1)])
    e = e[e[:, 0] != e[:, 1]]
    return torch.unique(e, dim=0).T.contiguous()


def make_loss(kind: str = "uniform_l1", weight: float = 0.05, faces=None, n_vertices: int | None = None,
              device=None, edges=None) -> "MeshLoss":
    """The training loss (docs/contracts.md): ``loss(pred, target)`` on (B,V,3) model-space tensors."""
    if edges is None:
        if faces is None or n_vertices is None:
            raise ValueError("make_loss needs faces and n_vertices (or edges)")
        edges = template_edges(faces, int(n_vertices))
    loss = MeshLoss(edges, int(n_vertices), kind, weight)
    return loss.to(device) if device is not None else loss


class MeshLoss(nn.Module):
    def __init__(self, edges: torch.Tensor, n_vertices: int, laplacian: str = "uniform_l1",
                 gamma: float = 0.05):
        super().__init__()
        if laplacian not in LAPLACIANS:
            raise UserError(f"train.laplacian: unknown value {laplacian!r} (expected one of {LAPLACIANS})")
        self.laplacian, self.gamma, self.n = laplacian, float(gamma), int(n_vertices)
        edges = torch.as_tensor(edges).long()
        src, dst = edges[0], edges[1]
        deg = torch.zeros(self.n).index_add_(0, src, torch.ones(src.numel()))
        self.register_buffer("src", src, persistent=False)
        self.register_buffer("dst", dst, persistent=False)
        self.register_buffer("deg", deg, persistent=False)

    @classmethod
    def from_context(cls, context, laplacian: str = "uniform_l1", gamma: float = 0.05) -> "MeshLoss":
        return cls(context.edges, context.n_vertices, laplacian, gamma)

    def laplace(self, x: torch.Tensor) -> torch.Tensor:
        """δ(x) for x (B, V, 3): uniform (x − neighbour mean) or combinatorial (deg·x − Σ nbrs)."""
        nsum = x.new_zeros(x.shape).index_add_(1, self.src, x.index_select(1, self.dst))
        if self.laplacian == "combinatorial_l2":
            return self.deg[None, :, None].to(x.dtype) * x - nsum
        isolated = self.deg == 0
        mean = nsum / self.deg.clamp(min=1)[None, :, None].to(x.dtype)
        return torch.where(isolated[None, :, None], torch.zeros_like(x), x - mean)

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return self.terms(pred, target)["loss"]

    def terms(self, pred: torch.Tensor, target: torch.Tensor) -> dict:
        if pred.shape != target.shape or pred.shape[-2] != self.n:
            raise UserError(f"loss: prediction {tuple(pred.shape)} and target {tuple(target.shape)} "
                            f"must both be (B,{self.n},3)")
        diff = pred - target
        rec = diff.abs().mean()
        if self.laplacian == "off":
            return {"loss": rec, "rec": rec, "lap": torch.zeros_like(rec)}
        d = self.laplace(diff)
        lap = d.abs().mean() if self.laplacian == "uniform_l1" else d.norm(dim=-1).mean()
        return {"loss": rec + self.gamma * lap, "rec": rec, "lap": lap}
