"""Losses (paper Eqs. 8–10, SPEC §5): L1 + γ·uniform-Laplacian L1, combinatorial L2, off."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from data_pipelines.errors import UserError
from methods.losses import MeshLoss, make_loss, template_edges
from methods_fixtures import face_like


def _naive(pred, target, F, V, kind, gamma):
    nbrs = [set() for _ in range(V)]
    for f in F:
        for a in f:
            for b in f:
                if a != b:
                    nbrs[a].add(int(b))
    d = (pred - target).double().numpy()
    rec = np.abs(d).mean()
    if kind == "off":
        return rec
    lap = np.zeros_like(d)
    for i in range(V):
        nb = sorted(nbrs[i])
        if kind == "uniform_l1":
            lap[:, i] = d[:, i] - d[:, nb].mean(1)
        else:
            lap[:, i] = len(nb) * d[:, i] - d[:, nb].sum(1)
    lap_term = np.abs(lap).mean() if kind == "uniform_l1" else np.linalg.norm(lap, axis=-1).mean()
    return rec + gamma * lap_term


@pytest.mark.parametrize("kind", ["uniform_l1", "combinatorial_l2", "off"])
def test_matches_per_vertex_definition(kind):
    V, F, _, _ = face_like()
    V, F = V[:60], F[(F < 60).all(1)]                      # the first component's first 60 vertices
    torch.manual_seed(0)
    pred, target = torch.randn(3, 60, 3), torch.randn(3, 60, 3)
    loss = make_loss(kind=kind, weight=0.05, faces=F, n_vertices=60)
    np.testing.assert_allclose(float(loss(pred, target)), _naive(pred, target, F, 60, kind, 0.05), rtol=1e-5)


def test_laplacian_terms_and_invariances():
    V, F, _, _ = face_like()
    n = len(V)
    loss = MeshLoss(template_edges(F, n), n, "uniform_l1", 0.05)
    x = torch.as_tensor(V, dtype=torch.float32)[None]
    t = x + torch.tensor([0.1, -0.2, 0.3])                 # a translation: L1 > 0, Laplacian term 0
    parts = loss.terms(t, x)
    assert parts["rec"] > 0 and float(parts["lap"]) < 1e-6
    torch.testing.assert_close(parts["loss"], parts["rec"])
    noisy = x + 0.01 * torch.randn_like(x)
    assert float(loss.terms(noisy, x)["lap"]) > 0.005
    g = torch.zeros_like(x, requires_grad=True)
    loss(x + g, x).backward()                              # differentiable at the optimum (subgradient 0)
    assert torch.isfinite(g.grad).all()
    with pytest.raises(UserError, match="laplacian"):
        MeshLoss(template_edges(F, n), n, "cotangent")
    with pytest.raises(UserError):
        loss(x[:, :10], x[:, :10])
