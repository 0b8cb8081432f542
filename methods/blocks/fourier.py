"""Fourier features of spherical coordinates (paper Eq. 2 and Eq. 3).

Eq. 2: θ̂ = atan2(√(x²+y²), z)/π ∈ [0, 1], φ̂ = atan2(y, x)/(2π) + 0.5 ∈ [0, 1].
Eq. 3: γ(p) = (sin(s·2^k·p), cos(s·2^k·p)) for k = 0..L−1 and p ∈ {θ̂, φ̂}; L = 10 → 40 features.
The paper writes s = π (``fourier_scale: pi``, default); the reference code uses s = 2π
(``fourier_scale: 2pi``), which makes φ̂ exactly periodic but gives both poles the same code.
Feature order per k follows the reference code: [sin θ̂, sin φ̂, cos θ̂, cos φ̂].

Everything up to the sine/cosine is evaluated in float64 (sphere points stay float64 until
Fourier-encoded); the result is cast to float32.
"""
from __future__ import annotations

import math

import torch

from data_pipelines.errors import UserError

SCALES = {"pi": math.pi, "2pi": 2.0 * math.pi}


def fourier_scale(name: str | float) -> float:
    """Map a ``method.fourier_scale`` value (``pi`` | ``2pi`` | a number) to s."""
    if isinstance(name, (int, float)):
        return float(name)
    key = str(name).strip().lower().replace("π", "pi").replace("*", "")
    if key not in SCALES:
        raise UserError(f"method.fourier_scale: unknown value {name!r} (expected 'pi' or '2pi')")
    return SCALES[key]


def theta_phi(sphere: torch.Tensor) -> torch.Tensor:
    """Paper Eq. 2 on unit vectors (..., 3) → (..., 2) normalised (θ̂, φ̂), in float64."""
    s = sphere.to(torch.float64)
    x, y, z = s.unbind(-1)
    theta = torch.atan2(torch.sqrt(x * x + y * y), z) / math.pi
    phi = torch.atan2(y, x) / (2.0 * math.pi) + 0.5
    return torch.stack([theta, phi], dim=-1)


def fourier_features(tp: torch.Tensor, n_freqs: int = 10, scale: float = math.pi,
                     dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Paper Eq. 3: (..., 2) (θ̂, φ̂) → (..., 4·n_freqs) Fourier code (computed in float64)."""
    tp = tp.to(torch.float64)
    freqs = scale * (2.0 ** torch.arange(n_freqs, dtype=torch.float64, device=tp.device))
    arg = tp[..., None, :] * freqs[:, None]               # (..., L, 2)
    feats = torch.cat([torch.sin(arg), torch.cos(arg)], dim=-1)   # (..., L, 4): sinθ sinφ cosθ cosφ
    return feats.reshape(*tp.shape[:-1], 4 * n_freqs).to(dtype)


def sphere_code(sphere: torch.Tensor, n_freqs: int = 10, scale: float = math.pi) -> torch.Tensor:
    """γ(θ̂(s), φ̂(s)) of unit vectors (..., 3) → (..., 4·n_freqs) float32."""
    return fourier_features(theta_phi(sphere), n_freqs, scale)
