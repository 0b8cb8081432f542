"""LSA-Conv and LSA-small conv (Gao et al., AAAI 2021; SPEC §4; reference_code.md §3.1, §5).

Both gather, for every vertex n of a level, the K = 9 features of its neighbourhood (slot 0 =
itself, padding = the dummy row N, which is zero), and re-weight the K slots with a K×K matrix A_n
before a shared Linear(K·C → C′):  y_{n,t,:} = Σ_k A_n[k, t] · x_{nbr(n,k),:}.

* ``LSAConv`` (the encoder's full LSA-Conv): a free learnable A_n per vertex (identity init),
  ELU, Linear(9C → C′), activation, plus a residual Linear(C → C′) of the input.
  Parameters: 9C·C′ + C′ + (N+1)·81 + C·C′ + C′ (the reference keeps a matrix for the dummy row).
* ``LSASmallConv`` (decoder of the LSA-small baseline): A_n = Σ_s c_{n,s} B_s over 8 shared bases
  B_s (identity init) with per-vertex coefficients c (init 1/8), ELU, Linear(9C → C′), activation,
  no residual. Parameters: 9C·C′ + C′ + 8·(N+1) + 8·81.

Difference from the reference code: the input's dummy row is always zeroed here; the reference
zeroes it only in LSA-Conv, not in LSA-small (reference_code.md §8.20), which leaves the first
decoder Linear's dummy output live.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

K = 9


def lsa_conv_params(c_in: int, c_out: int, n_vertices: int, k: int = K) -> int:
    return k * c_in * c_out + c_out + (n_vertices + 1) * k * k + c_in * c_out + c_out


def lsa_small_params(c_in: int, c_out: int, n_vertices: int, k: int = K, bases: int = 8) -> int:
    return k * c_in * c_out + c_out + bases * (n_vertices + 1) + bases * k * k


def _zero_dummy(x: torch.Tensor) -> torch.Tensor:
    mask = torch.ones(x.shape[1], 1, dtype=x.dtype, device=x.device)
    mask[-1] = 0
    return x * mask


def _mix(x: torch.Tensor, nbr: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """x (B, N+1, C), nbr (N, K), a (N, K, K) → (B, N, K·C) with y[n,t] = Σ_k a[n,k,t] x[nbr[n,k]]."""
    b, _, c = x.shape
    n, k = nbr.shape
    g = x.index_select(1, nbr.reshape(-1)).reshape(b, n, k, c)
    y = torch.einsum("nkt,bnkc->bntc", a, g)
    return y.reshape(b, n, k * c)


class LSAConv(nn.Module):
    """Full LSA-Conv layer (encoder). Input/output (B, N+1, C) with a zero dummy row."""

    def __init__(self, c_in: int, c_out: int, neighbours: torch.Tensor, activation: str = "elu"):
        super().__init__()
        self.register_buffer("nbr", neighbours.long(), persistent=False)
        n = neighbours.shape[0]
        k = neighbours.shape[1]
        self.adjweight = nn.Parameter(torch.eye(k).repeat(n + 1, 1, 1))   # per-vertex K×K (+ dummy)
        # exempt from weight decay (``train.no_decay``): per vertex, and the code's ``adjweight``
        self.no_decay = {"per_vertex": ("adjweight",), "reference": ("adjweight",)}
        self.linear = nn.Linear(k * c_in, c_out)
        self.residual = nn.Linear(c_in, c_out)
        self.act = activation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = _zero_dummy(x)
        n = self.nbr.shape[0]
        y = F.elu(_mix(x, self.nbr, self.adjweight[:n]))
        y = self.linear(y)
        if self.act == "elu":
            y = F.elu(y)
        y = y + self.residual(x[:, :n])
        return torch.cat([y, y.new_zeros(y.shape[0], 1, y.shape[2])], dim=1)


class LSASmallConv(nn.Module):
    """LSA-small conv (8 shared bases). Input/output (B, N+1, C) with a zero dummy row."""

    def __init__(self, c_in: int, c_out: int, neighbours: torch.Tensor, activation: str = "elu",
                 bases: int = 8):
        super().__init__()
        self.register_buffer("nbr", neighbours.long(), persistent=False)
        n, k = neighbours.shape
        self.coefficients = nn.Parameter(torch.full((n + 1, bases), 1.0 / bases))  # c_{n,s}, per vertex
        self.bases = nn.Parameter(torch.eye(k).repeat(bases, 1, 1))                # B_s, shared
        # exempt from weight decay (``train.no_decay``): SPEC §5 exempts the per-vertex parameters;
        # the reference code's PaiConvSmall names its shared bank ``adjweight`` and exempts that,
        # decaying the per-vertex coefficients (its ``v``)
        self.no_decay = {"per_vertex": ("coefficients",), "reference": ("bases",)}
        self.linear = nn.Linear(k * c_in, c_out)
        self.act = activation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = _zero_dummy(x)
        n = self.nbr.shape[0]
        a = torch.einsum("ns,skt->nkt", self.coefficients[:n], self.bases)
        y = self.linear(F.elu(_mix(x, self.nbr, a)))
        if self.act == "elu":
            y = F.elu(y)
        return torch.cat([y, y.new_zeros(y.shape[0], 1, y.shape[2])], dim=1)
