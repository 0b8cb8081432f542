"""SIS global (paper Eq. 4): shapes, gradients, arbitrary-resolution decoding, continuity, overfit."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from data_pipelines.errors import UserError
from methods.sis import SIS
from methods_fixtures import grads_everywhere, one_thread, overfit, single_mesh

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def mesh():
    return single_mesh()


def test_shapes_and_gradients(mesh):
    ctx, x = mesh
    torch.manual_seed(0)
    m = SIS(ctx, depths=[5, 3, 3], widths=[40, 12, 12])
    assert m.continuous and len(m.decoders) == 2            # head group + the two eyes batched
    y = m({"x": x.repeat(2, 1, 1)})
    assert y.shape == (2, ctx.n_vertices, 3) and torch.isfinite(y).all()
    assert grads_everywhere(m, (y - x).abs().mean()) == []
    assert m.decoders[0].in_dim == 64 + 40


def test_decode_at_own_sphere_points_equals_template_decode(mesh):
    ctx, x = mesh
    torch.manual_seed(0)
    m = SIS(ctx, budget=16000)
    with torch.no_grad():
        z = m.encode({"x": x})
        perm = torch.randperm(ctx.n_vertices)
        q = ctx.query_from_sphere(ctx.sphere[perm], ctx.part[perm])
        torch.testing.assert_close(m.decode(z, q), m.decode(z)[:, perm], rtol=1e-5, atol=1e-5)


def test_dense_decoding_is_continuous(mesh):
    """Queries at a denser point set (4 random points in every template face) decode, and nearby
    sphere points give nearby outputs: |Δy| / |Δs| stays bounded as Δs shrinks (a piecewise-
    constant, e.g. nearest-vertex, decoder would jump at cell borders and fail the bound)."""
    ctx, x = mesh
    torch.manual_seed(0)
    m = SIS(ctx, budget=16000)
    rng = np.random.default_rng(0)
    F = ctx.faces.numpy()
    fid = np.repeat(np.arange(len(F)), 4)
    bary = rng.dirichlet(np.ones(3), size=len(fid))
    q = ctx.query_from_faces(fid, bary)
    assert q["sphere"].dtype == torch.float64
    with torch.no_grad():
        z = m.encode({"x": x})
        y = m.decode(z, q)
        assert y.shape == (1, len(fid), 3) and torch.isfinite(y).all()
        ratios = []
        for eps in (1e-3, 1e-5):
            d = torch.as_tensor(rng.normal(size=(len(fid), 3)))
            s2 = q["sphere"] + eps * d / d.norm(dim=1, keepdim=True)
            y2 = m.decode(z, ctx.query_from_sphere(s2, q["part"]))
            step = (s2 / s2.norm(dim=1, keepdim=True) - q["sphere"]).norm(dim=1)
            ratios.append(float(((y2 - y)[0].norm(dim=1) / step).max()))
    # measured max ratio ≈ 20–60 at both scales; a jump of 0.01 over 1e-5 would give 1e3
    assert ratios[1] < 500 and ratios[1] < 3 * ratios[0] + 1


def test_overfits_single_mesh(mesh):
    """150 Adam steps (lr 3e-3, linear decay), decoder 16K: measured final L1 0.0175–0.0189 over 3
    seeds (start ≈ 0.25; predicting the mean gives 0.20). Threshold 0.03 ≈ 1.6× the worst seed."""
    ctx, x = mesh
    torch.manual_seed(0)
    first, final = overfit(SIS(ctx, budget=16000), {"x": x}, x, 150)
    assert first > 0.15 and final < 0.03


def test_fourier_scale_and_bad_config(mesh):
    ctx, _ = mesh
    a, b = SIS(ctx, budget=16000, fourier_scale="pi"), SIS(ctx, budget=16000, fourier_scale="2pi")
    assert a.decoder_parameters() == b.decoder_parameters()
    assert not torch.allclose(a.gamma_template, b.gamma_template)
    with pytest.raises(UserError, match="3 parts"):
        SIS(ctx, depths=[5, 3], widths=[64, 16])
    with pytest.raises(UserError, match="NaN"):
        m = SIS(ctx, budget=16000)
        m({"x": torch.full((1, ctx.n_vertices, 3), float("nan"))})
    with pytest.raises(UserError, match="shape"):
        SIS(ctx, budget=16000)({"x": torch.zeros(1, 10, 3)})
