"""TDeform baseline: template + offset vs mean_direct, xyz-continuous decoding, overfit."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from data_pipelines.errors import UserError
from methods.budget import tdeform_decoder_params
from methods.tdeform import TDeform
from methods_fixtures import grads_everywhere, one_thread, overfit, single_mesh

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def mesh():
    return single_mesh()


def _zero_last(m):
    with torch.no_grad():
        m.mlp.weights[-1].zero_()
        m.mlp.biases[-1].zero_()


def test_bases_and_gradients(mesh):
    ctx, x = mesh
    torch.manual_seed(0)
    m = TDeform(ctx, depth=4, width=32)
    assert m.continuous and m.decoder_parameters() == tdeform_decoder_params(4, 32)
    y = m({"x": x.repeat(2, 1, 1)})
    assert y.shape == (2, ctx.n_vertices, 3)
    assert grads_everywhere(m, (y - x).abs().mean()) == []
    _zero_last(m)                                   # zero offset → the normalised template
    with torch.no_grad():
        torch.testing.assert_close(m({"x": x})[0], (ctx.xyz - ctx.mean) / ctx.std)
    md = TDeform(ctx, depth=4, width=32, base="mean_direct")
    _zero_last(md)
    with torch.no_grad():
        assert md({"x": x}).abs().max() == 0         # mean_direct predicts positions directly
    with pytest.raises(UserError, match="base"):
        TDeform(ctx, base="offset")


def test_dense_query_in_xyz_space(mesh):
    ctx, x = mesh
    torch.manual_seed(0)
    m = TDeform(ctx, depth=4, width=32)
    F = ctx.faces.numpy()
    q = ctx.query_from_faces(np.arange(len(F)), np.full((len(F), 3), 1 / 3))
    with torch.no_grad():
        z = m.encode({"x": x})
        y = m.decode(z, q)
        corners = m.decode(z)[0][torch.as_tensor(F)]          # (F, 3, 3)
    assert y.shape == (1, len(F), 3)
    # a face centre decodes close to its corners' mean (smooth in xyz; ~1 mm faces)
    assert (y[0] - corners.mean(1)).abs().max() < 0.5


def test_overfits_single_mesh(mesh):
    """300 Adam steps (lr 3e-3, linear decay), 16K budget: measured final L1 0.076–0.078 over 3
    seeds (start ≈ 0.22; the template alone scores 0.203). Threshold 0.10. With the reference
    code's raw-metre input (``input_scale=metres``) the loss stays ≥ 0.19 over 1,000 steps."""
    ctx, x = mesh
    torch.manual_seed(0)
    first, final = overfit(TDeform(ctx, budget=16000), {"x": x}, x, 300)
    assert first > 0.15 and final < 0.10
