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

Speed (results/perf.md, issue 12): hidden widths that are not a multiple of ``PAD`` (8 floats, one
AVX2 register) are zero-padded *inside* ``forward`` — CPU GEMMs at width 261 (TDeform's budget
width) run ~1.5× slower than at 256 or 264. The padded units have zero weights and bias, so their
pre-activation is 0, act(0) = 0 for every activation here, and their gradient is 0: the function,
the parameters (shapes, count, state_dict) and their gradients are unchanged (up to round-off).
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

PAD = 8   # hidden widths are padded to a multiple of this inside forward (see above)

ACTIVATIONS = {"gelu": F.gelu, "relu": F.relu, "elu": F.elu, "identity": lambda x: x}


class _Baddbmm(torch.autograd.Function):
    """``torch.baddbmm(acc, h, w)`` whose backward multiplies by a *contiguous* wᵀ.

    Autograd's own backward computes grad_h = grad @ wᵀ with wᵀ a transposed view, and CPU ``bmm``
    runs that layout ~12 % slower than a contiguous one (results/perf.md, issue 12 item 12; a
    W × W copy costs nothing beside an N × W × W product). The gradients are the same operations on
    the same values — bit-identical to autograd's (tests/test_methods_blocks.py)."""

    @staticmethod
    def forward(ctx, acc: torch.Tensor, h: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(h, w)
        ctx.acc_shape = acc.shape
        return torch.baddbmm(acc, h, w)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        h, w = ctx.saved_tensors
        g_acc = grad.sum_to_size(ctx.acc_shape) if ctx.needs_input_grad[0] else None
        g_h = torch.bmm(grad, w.transpose(1, 2).contiguous()) if ctx.needs_input_grad[1] else None
        g_w = torch.bmm(h.transpose(1, 2), grad) if ctx.needs_input_grad[2] else None
        return g_acc, g_h, g_w


def baddbmm(acc: torch.Tensor, h: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """acc + h @ w (batched); ``_Baddbmm``'s faster backward where autograd records it in fp32 —
    under autocast the plain op, whose casts autocast inserts (a custom Function would bypass them)."""
    if not torch.is_grad_enabled() or torch.is_autocast_enabled(h.device.type):
        return torch.baddbmm(acc, h, w)
    return _Baddbmm.apply(acc, h, w)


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
        self.pad = (-width) % PAD
        self.act = ACTIVATIONS[activation]
        fan_in = mlp_fan_ins(in_dim, depth, width)
        outs = [width] * depth + [out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for i, o in zip(fan_in, outs):
            bound = 1.0 / math.sqrt(i)          # nn.Linear's default initialisation
            self.weights.append(nn.Parameter(torch.empty(groups, i, o).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(groups, 1, o).uniform_(-bound, bound)))

    def _w(self, layer: int) -> torch.Tensor:
        """Weights of ``layer``, hidden rows/columns zero-padded to width + ``pad``."""
        w = self.weights[layer]
        if not self.pad:
            return w
        return F.pad(w, (0, self.pad if layer < self.depth else 0, 0, self.pad if layer > 0 else 0))

    def _b(self, layer: int) -> torch.Tensor:
        b = self.biases[layer]
        return F.pad(b, (0, self.pad)) if self.pad and layer < self.depth else b

    def _project(self, layer: int, pieces: Sequence[torch.Tensor], dtype: torch.dtype | None = None) -> torch.Tensor:
        """Σ_i piece_i @ W[layer][rows of piece i] + b[layer]; pieces broadcast to (G, *, n, d_i).

        Each piece is multiplied in its own (small) shape with one ``bmm`` (a per-mesh latent once
        per mesh; no broadcast copies of the weights), the bias is added to the smallest term, and
        the terms are summed with broadcasting: a single pass over the full (G, *, n, W) result."""
        w = self._w(layer)
        G, W = w.shape[0], w.shape[2]
        terms, row = [], 0
        for p in pieces:
            d = p.shape[-1]
            lead = p.shape[1:-1]
            t = torch.bmm(p.reshape(G, -1, d), w[:, row:row + d]) if p.shape[0] == G else \
                torch.matmul(p, w[:, row:row + d].reshape(G, *([1] * (p.dim() - 3)), d, W))
            terms.append(t.reshape(G, *lead, W))
            row += d
        dtype = dtype or terms[0].dtype
        terms = [t.to(dtype) for t in terms]
        small = min(range(len(terms)), key=lambda i: terms[i].numel())
        b = self._b(layer).to(dtype)
        terms[small] = terms[small] + b.reshape(G, *([1] * (terms[small].dim() - 2)), W)
        out = terms[0]
        for t in terms[1:]:
            out = out + t
        return out

    def forward(self, x: torch.Tensor | Sequence[torch.Tensor]) -> torch.Tensor:
        """x: (G, N, in) or a list of pieces broadcastable to (G, ..., n, d_i) (concatenated
        along the last axis they form the input). Returns (G, N, out) with N = prod of the
        broadcast leading dims after G.

        Same function as Linear/act layers on the concatenated input; the first and the skip
        layer take the input as pieces (``_project``), and the skip term enters its layer as the
        ``baddbmm`` accumulator (h @ W_h + skip in one GEMM, no separate full-size add)."""
        pieces = [x] if torch.is_tensor(x) else list(x)
        h = self._project(0, pieces)
        lead = self._lead(pieces)
        h = torch.broadcast_to(h, (self.groups, *lead, h.shape[-1])).reshape(self.groups, -1, h.shape[-1])
        n = h.shape[1]
        for layer in range(1, self.depth + 1):
            h = self.act(h)
            if layer == self.skip_layer:
                skip = self._project(layer, pieces, h.dtype)        # includes this layer's bias
                skip = torch.broadcast_to(skip, (self.groups, *lead, skip.shape[-1])).reshape(self.groups, n, -1)
                h = baddbmm(skip, h, self._w(layer)[:, self.in_dim:])
            else:
                h = baddbmm(self._b(layer), h, self._w(layer))
        return h

    @staticmethod
    def _lead(pieces: Sequence[torch.Tensor]) -> tuple[int, ...]:
        shape = torch.broadcast_shapes(*[p.shape[1:-1] for p in pieces])
        return tuple(shape)
