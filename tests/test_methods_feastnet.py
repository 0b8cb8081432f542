"""FeaStNet baseline: PyG FeaStConv on each level's 1-ring (+ self loops), batched graphs."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from methods.budget import feastnet_decoder_params
from methods.feastnet import FeaStNet
from methods_fixtures import grads_everywhere, hierarchy, one_thread, overfit, single_mesh

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def mesh():
    return single_mesh()


def test_graph_is_the_one_ring_of_each_level(mesh):
    ctx, _ = mesh
    h = hierarchy()
    for l, F in enumerate(h.faces):
        e = set(map(tuple, ctx.level_edges[l].T.tolist()))
        want = {(int(a), int(b)) for f in F for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
        want |= {(b, a) for a, b in want}
        assert e == want and all(a != b for a, b in e)       # no self loops: PyG adds them


def test_batched_graph_equals_per_mesh(mesh):
    ctx, x = mesh
    torch.manual_seed(0)
    m = FeaStNet(ctx, channels=[16, 8, 8, 3])
    xb = torch.cat([x, x.flip(1)])
    with torch.no_grad():
        both = m({"x": xb})
        torch.testing.assert_close(both[1:], m({"x": xb[1:]}), rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(both[:1], m({"x": xb[:1]}), rtol=1e-5, atol=1e-5)


def test_shapes_gradients_counts(mesh):
    ctx, x = mesh
    torch.manual_seed(0)
    m = FeaStNet(ctx, channels=[16, 8, 8, 3])
    assert not m.continuous
    y = m({"x": x.repeat(2, 1, 1)})
    assert y.shape == (2, ctx.n_vertices, 3)
    assert grads_everywhere(m, (y - x).abs().mean()) == []
    assert m.decoder_parameters() == feastnet_decoder_params(ctx.level_sizes, [16, 8, 8, 3])


def test_overfits_single_mesh(mesh):
    """150 Adam steps (lr 3e-3, linear decay), channels [32, 16, 16, 3]: measured final L1
    0.0143–0.0170 over 3 seeds (start ≈ 0.22). Threshold 0.03 ≈ 1.8× the worst seed."""
    ctx, x = mesh
    torch.manual_seed(0)
    first, final = overfit(FeaStNet(ctx, channels=[32, 16, 16, 3]), {"x": x}, x, 150)
    assert first > 0.15 and final < 0.03


@pytest.mark.parametrize("c_in,c_out", [(16, 8), (8, 3), (5, 12)])
def test_layer_equals_pyg_feastconv_on_fixed_weights(mesh, c_in, c_out):
    """Our per-vertex FeaSt layer (both paths: mix-then-project and, for H·C_out < C_in,
    project-then-mix) = PyG's FeaStConv on the batched block-diagonal graph with its self loops,
    same parameters: outputs and the gradients of input and every parameter within round-off
    (compared in float64, where round-off is ~1e-15: a wrong formula cannot hide in it)."""
    from torch_geometric.nn import FeaStConv

    from methods.feastnet import FeaStLayer

    ctx, _ = mesh
    torch.manual_seed(0)
    n, e = ctx.level_sizes[0], ctx.level_edges[0]
    layer = FeaStLayer(c_in, c_out, e, n, 3, last=True)
    with torch.no_grad():
        layer.conv.c.normal_(0, 1.0)                  # heads far from uniform
    ref = FeaStConv(c_in, c_out, heads=3, add_self_loops=True)
    ref.load_state_dict(layer.conv.state_dict())
    layer.double(), ref.double()
    B = 2
    x = torch.randn(B, n, c_in, dtype=torch.float64, requires_grad=True)
    edges = torch.cat([e + b * n for b in range(B)], 1)
    y_ref = ref(x.reshape(B * n, c_in), edges).reshape(B, n, c_out)
    y_ref.square().sum().backward()
    g_ref = [x.grad.clone()] + [p.grad.clone() for p in ref.parameters()]
    x.grad = None
    y = layer(x)
    y.square().sum().backward()
    torch.testing.assert_close(y, y_ref, rtol=1e-10, atol=1e-12)
    for a, b in zip([x.grad] + [p.grad for p in layer.conv.parameters()], g_ref):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-11)
