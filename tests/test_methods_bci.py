"""BCI: barycentric interpolation of the sampled inputs; exact for coordinates linear in the
(chordal) sphere point; metric-space interpolation with per-vertex stats."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from methods.bci import BCI
from methods_fixtures import make_context, sr_batch


def test_bci_exact_for_linear_coordinates():
    rng = np.random.default_rng(0)
    base = make_context()
    V = base.xyz.numpy().astype(np.float64)
    mean, std = V + rng.normal(0, 0.01, V.shape), rng.uniform(0.5, 2.0, V.shape) * 1e-2
    ctx = make_context(mean=mean, std=std)
    A, b = rng.normal(size=(3, 3)), rng.normal(size=3)
    S = ctx.sphere.numpy()
    X = S @ A.T + b                                   # metres, linear in the sphere point
    x = torch.as_tensor((X - mean) / std, dtype=torch.float32)[None]
    batch, _ = sr_batch(ctx, x, 200)
    m = BCI(ctx)
    assert m.decoder_parameters() == 0 and m.total_parameters() == 0 and m.trainable is False
    with torch.no_grad():
        y = m(batch)[0].double().numpy() * std + mean                  # back to metres
    sr = batch["sr"]
    sid, tri, lam = sr.sample_ids[0].numpy(), sr.tri[0].numpy(), sr.bary[0].numpy()
    p = (lam[..., None] * S[sid][tri]).sum(1)                          # point on the hull facet
    np.testing.assert_allclose(y, p @ A.T + b, atol=2e-7)              # exact up to float32 I/O
    sampled = sid                                                       # at samples: the input itself
    np.testing.assert_allclose(y[sampled], X[sampled], atol=2e-7)
    # "input" space interpolates the normalised values instead: not exact with per-vertex stats
    with torch.no_grad():
        yi = BCI(ctx, space="input")(batch)[0].double().numpy() * std + mean
    assert np.abs(yi - (p @ A.T + b)).max() > 1e-3
