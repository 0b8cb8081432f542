"""MLP with a mid skip (SPEC §4 "MLP with skip"; the reference code's "Nerf" MLP).

D hidden linear layers of width W, each followed by GELU (the reference code's activation; the
paper names none), the network input concatenated again ([x, h]) after hidden layer ⌊D/2⌋
(0-based), then a linear output layer. Parameter count (``mlp_params``): Σ over the D+1 linear layers of fan_in·fan_out +
fan_out, where the layer after hidden layer ⌊D/2⌋ has fan_in W + in (for D ≤ 2 that is the output
layer). E.g. in 104, D5, W256 → 317,443; in 104, D3, W80 → 29,923 (reference_code.md §3.3).

``GroupedMLP`` holds G MLPs of identical shape as stacked weights (G, fan_in, fan_out) and runs
them with ``torch.bmm`` — one call per layer for all parts of equal shape (SPEC §4, speed).
Its first layer and the skip layer accept the input as *pieces* (e.g. a per-mesh latent z and a
per-query Fourier code) that are projected separately and added with broadcasting, so a latent
shared by all queries of a mesh is multiplied once per mesh, not once per query.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

ACTIVATIONS = {"gelu": F.gelu, "relu": F.relu, "elu": F.elu, "identity": lambda x: x}


def mlp_params(in_dim: int, depth: int, width: int, out_dim: int = 3) -> int:
    """Exact parameter count of one MLP with mid skip (D = ``depth`` hidden layers)."""
    fan_in = mlp_fan_ins(in_dim, depth, width)
    outs = [width] * depth + [out_dim]
    return sum(i * o + o for i, o in zip(fan_in, outs))


def mlp_fan_ins(in_dim: int, depth: int, width: int) -> list[int]:
    """Fan-in of each of the D+1 linear layers (the one after hidden layer ⌊D/2⌋ gets W+in)."""
    if depth < 1 or width < 1:
        raise ValueError("MLP depth and width must be ≥ 1")
    fan = [in_dim] + [width] * depth
    fan[depth // 2 + 1] += in_dim
    return fan


class GroupedMLP(nn.Module):
    """G independent MLPs with mid skip, same (in, D, W, out), evaluated with ``torch.bmm``."""

    def __init__(self, groups: int, in_dim: int, depth: int, width: int, out_dim: int = 3,
                 activation: str = "gelu"):
        super().__init__()
        self.groups, self.in_dim, self.depth, self.width, self.out_dim = groups, in_dim, depth, width, out_dim
        self.skip_layer = depth // 2 + 1
        self.act = ACTIVATIONS[activation]
        fan_in = mlp_fan_ins(in_dim, depth, width)
        outs = [width] * depth + [out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for i, o in zip(fan_in, outs):
            bound = 1.0 / math.sqrt(i)          # nn.Linear's default initialisation
            self.weights.append(nn.Parameter(torch.empty(groups, i, o).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(groups, 1, o).uniform_(-bound, bound)))

    def _project(self, layer: int, pieces: Sequence[torch.Tensor]) -> torch.Tensor:
        """Σ_i piece_i @ W[layer][rows of piece i]; pieces broadcast to (G, *, n, d_i)."""
        w = self.weights[layer]
        out, row = None, 0
        for p in pieces:
            d = p.shape[-1]
            wp = w[:, row:row + d]
            wp = wp.reshape(w.shape[0], *([1] * (p.dim() - 3)), d, w.shape[2])
            term = torch.matmul(p, wp)
            out = term if out is None else out + term
            row += d
        return out

    def forward(self, x: torch.Tensor | Sequence[torch.Tensor]) -> torch.Tensor:
        """x: (G, N, in) or a list of pieces broadcastable to (G, ..., n, d_i) (concatenated
        along the last axis they form the input). Returns (G, N, out) with N = prod of the
        broadcast leading dims after G."""
        pieces = [x] if torch.is_tensor(x) else list(x)
        h = self._project(0, pieces)
        h = h + self.biases[0].to(h.dtype).reshape(self.groups, *([1] * (h.dim() - 2)), -1)
        h = h.reshape(self.groups, -1, h.shape[-1])
        n = h.shape[1]
        for layer in range(1, self.depth + 1):
            h = self.act(h)
            if layer == self.skip_layer:
                skip = self._project(layer, pieces)
                skip = torch.broadcast_to(skip, (self.groups, *self._lead(pieces), skip.shape[-1]))
                skip = skip.reshape(self.groups, n, -1)
                w_h = self.weights[layer][:, self.in_dim:]
                h = torch.baddbmm(self.biases[layer], h, w_h) + skip.to(h.dtype)
            else:
                h = torch.baddbmm(self.biases[layer], h, self.weights[layer])
        return h

    @staticmethod
    def _lead(pieces: Sequence[torch.Tensor]) -> tuple[int, ...]:
        shape = torch.broadcast_shapes(*[p.shape[1:-1] for p in pieces])
        return tuple(shape)
