"""Down-/up-sampling between hierarchy levels with D and U (SPEC §3.4).

Features are (B, N, C) or (B, N+1, C) with a trailing *dummy* row (the target of padded
neighbourhood slots; kept at zero). ``Resample`` applies a sparse (n_out × n_in) matrix given as
index/weight tensors with gather + ``index_add_`` — no dense matrix, no Python loop. With a dummy
row on the input the output gets one too (the reference code pads D and U by a corner 1 for it,
reference_code.md §3.1; here the dummy row is simply re-created as zeros).
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn


def sparse_to_tensors(m) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, tuple[int, int]]:
    """scipy.sparse / torch sparse / dense → (rows, cols, weights float32, shape)."""
    if torch.is_tensor(m):
        if m.is_sparse:
            m = m.coalesce()
            idx, val = m.indices(), m.values()
            return idx[0].long(), idx[1].long(), val.float(), tuple(m.shape)
        nz = m.nonzero(as_tuple=True)
        return nz[0].long(), nz[1].long(), m[nz].float(), tuple(m.shape)
    if hasattr(m, "tocoo"):
        c = m.tocoo()
        return (torch.as_tensor(c.row, dtype=torch.long), torch.as_tensor(c.col, dtype=torch.long),
                torch.as_tensor(c.data, dtype=torch.float32), tuple(c.shape))
    a = np.asarray(m)
    r, c = np.nonzero(a)
    return (torch.as_tensor(r, dtype=torch.long), torch.as_tensor(c, dtype=torch.long),
            torch.as_tensor(a[r, c], dtype=torch.float32), a.shape)


class Resample(nn.Module):
    """y = M x for a sparse M (n_out × n_in) stored as (rows, cols, weights) buffers."""

    def __init__(self, rows: torch.Tensor, cols: torch.Tensor, weights: torch.Tensor, shape):
        super().__init__()
        self.n_out, self.n_in = int(shape[0]), int(shape[1])
        self.register_buffer("rows", rows.long(), persistent=False)
        self.register_buffer("cols", cols.long(), persistent=False)
        self.register_buffer("weights", weights.float(), persistent=False)

    @classmethod
    def from_matrix(cls, m) -> "Resample":
        return cls(*sparse_to_tensors(m))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = x.shape[1]
        dummy = n == self.n_in + 1
        if not dummy and n != self.n_in:
            raise ValueError(f"Resample expects {self.n_in} (+1 dummy) rows, got {n}")
        vals = x.index_select(1, self.cols) * self.weights[None, :, None].to(x.dtype)
        out = x.new_zeros(x.shape[0], self.n_out + int(dummy), x.shape[2])
        return out.index_add(1, self.rows, vals)
