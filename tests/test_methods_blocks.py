"""Shared building blocks: Fourier features (Eqs. 2–3), MLP with mid skip, D/U resampling,
LSA-Conv / LSA-small conv, the mesh encoder's parameter count."""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
import torch

from methods.blocks.encoder import MeshEncoder, encoder_params
from methods.blocks.fourier import fourier_features, fourier_scale, sphere_code, theta_phi
from methods.blocks.lsa_conv import LSAConv, LSASmallConv, lsa_conv_params, lsa_small_params
from methods.blocks.mlp import GroupedMLP, mlp_params
from methods.blocks.pooling import Resample
from methods.context import TemplateContext
from data_pipelines.errors import UserError


def test_theta_phi_eq2_and_fourier_eq3():
    s = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]], dtype=torch.float64)
    tp = theta_phi(s)
    assert tp.dtype == torch.float64
    np.testing.assert_allclose(tp.numpy(), [[0, 0.5], [0.5, 0.5], [0.5, 0.75], [1.0, 0.5]], atol=1e-12)
    g = fourier_features(tp, 10, math.pi)
    assert g.shape == (4, 40) and g.dtype == torch.float32
    # block k: [sin θ, sin φ, cos θ, cos φ] at frequency π·2^k
    k, row = 3, 2
    th, ph = tp[row].tolist()
    f = math.pi * 2 ** k
    np.testing.assert_allclose(g[row, 4 * k:4 * k + 4].numpy(),
                               [math.sin(f * th), math.sin(f * ph), math.cos(f * th), math.cos(f * ph)], atol=1e-6)


def test_fourier_scale_pi_vs_2pi_poles():
    poles = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], dtype=torch.float64)
    g_pi, g_2pi = sphere_code(poles, 10, fourier_scale("pi")), sphere_code(poles, 10, fourier_scale("2pi"))
    assert not torch.allclose(g_pi[0], g_pi[1])          # paper: the poles differ
    assert torch.allclose(g_2pi[0], g_2pi[1], atol=1e-6)  # reference code: both poles the same code
    with pytest.raises(UserError):
        fourier_scale("3pi")


@pytest.mark.parametrize("in_dim,depth,width", [(104, 5, 256), (104, 3, 80), (67, 6, 20), (10, 1, 7), (10, 2, 5)])
def test_mlp_param_count(in_dim, depth, width):
    m = GroupedMLP(1, in_dim, depth, width)
    assert sum(p.numel() for p in m.parameters()) == mlp_params(in_dim, depth, width)


def test_mlp_reference_counts():
    assert mlp_params(104, 5, 256) == 317_443 and mlp_params(104, 3, 80) == 29_923   # reference_code §3.3
    assert mlp_params(104, 5, 101) == 62_623 and mlp_params(104, 4, 101) == 52_321


def test_grouped_mlp_pieces_equal_concatenation_and_groups_independent():
    torch.manual_seed(0)
    m = GroupedMLP(2, 7, 4, 9, 3)
    z = torch.randn(2, 5, 1, 4)          # (G, B, 1, 4) per-mesh piece
    q = torch.randn(2, 1, 6, 3)          # (G, 1, n, 3) per-query piece
    full = torch.cat([z.expand(2, 5, 6, 4), q.expand(2, 5, 6, 3)], -1).reshape(2, 30, 7)
    torch.testing.assert_close(m([z, q]), m(full), rtol=1e-5, atol=1e-5)
    # the skip really re-injects the input: zeroing that block of the skip layer changes the output
    y0 = m(full)
    with torch.no_grad():
        m.weights[m.skip_layer][1, :7] = 0
    y1 = m(full)
    torch.testing.assert_close(y0[0], y1[0])                 # group 0 untouched
    assert not torch.allclose(y0[1], y1[1])


def test_resample_matches_sparse_product_with_and_without_dummy():
    rng = np.random.default_rng(0)
    M = sp.random(7, 11, density=0.3, random_state=1, format="csr")
    r = Resample.from_matrix(M)
    x = torch.as_tensor(rng.normal(size=(2, 11, 4)), dtype=torch.float32)
    want = np.stack([M @ x[b].numpy() for b in range(2)])
    np.testing.assert_allclose(r(x).numpy(), want, atol=1e-5)
    xd = torch.cat([x, torch.full((2, 1, 4), 9.0)], 1)        # dummy row on input → zero dummy on output
    yd = r(xd)
    assert yd.shape == (2, 8, 4) and (yd[:, -1] == 0).all()
    np.testing.assert_allclose(yd[:, :7].numpy(), want, atol=1e-5)


def _nbrs(n=6):
    nb = np.full((n, 9), n)
    nb[:, 0] = np.arange(n)
    nb[:, 1] = (np.arange(n) + 1) % n
    nb[:, 2] = (np.arange(n) - 1) % n
    return torch.as_tensor(nb)


def test_lsa_conv_identity_init_is_plain_gather_and_counts():
    torch.manual_seed(0)
    nb = _nbrs()
    conv = LSAConv(3, 5, nb)
    assert sum(p.numel() for p in conv.parameters()) == lsa_conv_params(3, 5, 6)
    x = torch.randn(2, 7, 3)
    x[:, -1] = 100.0                                             # dummy row is ignored (zeroed)
    y = conv(x)
    assert y.shape == (2, 7, 5) and (y[:, -1] == 0).all()
    xz = x.clone()
    xz[:, -1] = 0
    g = xz[:, nb.reshape(-1)].reshape(2, 6, 9 * 3)                # identity A: plain concatenation
    want = torch.nn.functional.elu(conv.linear(torch.nn.functional.elu(g))) + conv.residual(xz[:, :6])
    torch.testing.assert_close(y[:, :6], want)
    small = LSASmallConv(3, 5, nb)
    assert sum(p.numel() for p in small.parameters()) == lsa_small_params(3, 5, 6)
    want_s = torch.nn.functional.elu(small.linear(torch.nn.functional.elu(g)))
    torch.testing.assert_close(small(x)[:, :6], want_s)          # Σ_s (1/8)·I = I at init
    small(x).sum().backward()
    assert small.coefficients.grad.abs().sum() > 0 and small.bases.grad.abs().sum() > 0


def _lsa_formula(x, nb, A, linear, act, residual=None):
    """The LSA formula written out, no fast path: y_{n,t} = Σ_k A_n[k,t] x_{nbr(n,k)}, ELU, Linear."""
    F = torch.nn.functional
    xz = torch.cat([x[:, :-1], torch.zeros_like(x[:, -1:])], 1)
    g = xz[:, nb]                                                 # (B, N, K, C)
    mixed = (A[None, :, :, :, None] * g[:, :, :, None, :]).sum(2)  # (B, N, T, C)
    y = F.linear(F.elu(mixed.flatten(2)), linear.weight, linear.bias)
    y = F.elu(y) if act == "elu" else y
    return y if residual is None else y + residual(xz[:, :-1])


@pytest.mark.parametrize("act", ["elu", "identity"])
def test_lsa_convs_equal_the_formula_on_fixed_weights_forward_and_gradients(act):
    """Random (not identity) mixing matrices, float64: output and every gradient of the in-place
    fast path equal autograd through the written-out formula."""
    torch.manual_seed(3)
    nb = _nbrs()
    for conv in (LSAConv(4, 5, nb, act), LSASmallConv(4, 5, nb, act)):
        conv = conv.double()
        with torch.no_grad():
            for p in conv.parameters():
                p.normal_()
        x = torch.randn(3, 7, 4, dtype=torch.float64, requires_grad=True)
        if isinstance(conv, LSAConv):
            A, res = conv.adjweight[:6], conv.residual
        else:
            A, res = torch.einsum("ns,skt->nkt", conv.coefficients[:6], conv.bases), None
        want = _lsa_formula(x, nb, A, conv.linear, act, res)
        w = torch.randn_like(want)
        grads_want = torch.autograd.grad((want * w).sum(), [x, *conv.parameters()])
        y = conv(x)
        assert (y[:, -1] == 0).all()
        torch.testing.assert_close(y[:, :6], want)
        grads = torch.autograd.grad((y[:, :6] * w).sum(), [x, *conv.parameters()])
        for g, gw in zip(grads, grads_want):
            torch.testing.assert_close(g, gw)


def test_encoder_count_coma_sizes():
    L = [5023, 1256, 314, 79, 20]
    assert encoder_params(L) == 821_332                          # reference_code.md §3.1
    ctx = TemplateContext.from_sizes(5023, [3931, 546, 546], L)
    enc = MeshEncoder(ctx)
    assert sum(p.numel() for p in enc.parameters()) == 821_332
    assert enc(torch.zeros(2, 5023, 3)).shape == (2, 64)


def _plain_mlp(m: GroupedMLP, x: torch.Tensor) -> torch.Tensor:
    """Reference: one Linear + activation per layer on the concatenated input, input re-concatenated
    before the skip layer (the pre-issue-12 forward, written as plainly as possible)."""
    h = x
    for layer in range(m.depth + 1):
        if layer == m.skip_layer:
            h = torch.cat([x, h], -1)
        h = torch.bmm(h, m.weights[layer]) + m.biases[layer]
        if layer < m.depth:
            h = m.act(h)
    return h


@pytest.mark.parametrize("width,activation", [(261, "gelu"), (13, "elu"), (16, "gelu"), (9, "relu")])
@pytest.mark.parametrize("depth", [2, 5])
def test_grouped_mlp_fast_path_equals_plain_layers_on_fixed_weights(width, activation, depth):
    """The optimised forward (pieces, folded biases, skip as GEMM accumulator, widths zero-padded to
    a multiple of 8) computes the plain MLP's outputs and parameter gradients within round-off."""
    torch.manual_seed(1)
    m = GroupedMLP(2, 7, depth, width, 3, activation)
    assert m.pad == (-width) % 8
    assert [tuple(w.shape[1:]) for w in m.weights][0] == (7, width)     # parameters keep their shapes
    z = torch.randn(2, 3, 1, 4)
    q = torch.randn(2, 1, 50, 3)
    full = torch.cat([z.expand(2, 3, 50, 4), q.expand(2, 3, 50, 3)], -1).reshape(2, 150, 7)
    ref = _plain_mlp(m, full)
    ref.square().sum().backward()
    g_ref = [p.grad.clone() for p in m.parameters()]
    m.zero_grad()
    out = m([z, q])
    out.square().sum().backward()
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-6)
    for a, b in zip([p.grad for p in m.parameters()], g_ref):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("acc_shape", [(3, 1, 13), (3, 40, 13)])
@pytest.mark.parametrize("groups", [1, 3])
def test_baddbmm_backward_is_bit_identical_to_autograds(acc_shape, groups):
    """methods.blocks.mlp.baddbmm's backward (contiguous wᵀ) gives autograd's gradients bit for bit,
    for a broadcast bias and a full-size accumulator (the skip term)."""
    from methods.blocks import mlp as mlp_mod

    acc_shape = (groups, *acc_shape[1:])
    g = torch.Generator().manual_seed(groups)
    leaves = [torch.randn(*s, generator=g, requires_grad=True) for s in (acc_shape, (groups, 40, 261), (groups, 261, 13))]
    grad = torch.randn(groups, 40, 13, generator=g)
    grads = []
    for fn in (torch.baddbmm, mlp_mod.baddbmm):
        out = fn(*leaves)
        assert fn is torch.baddbmm or out.grad_fn.name().endswith("_BaddbmmBackward")
        grads.append(torch.autograd.grad(out, leaves, grad))
        assert torch.equal(out, torch.baddbmm(*leaves))
    for a, b in zip(*grads):
        assert torch.equal(a, b)


def test_grouped_mlp_gradients_unchanged_by_the_baddbmm_backward(monkeypatch):
    """A whole TDeform-shaped MLP (width 261, padded): parameter gradients bit-identical with the
    plain autograd baddbmm."""
    from methods.blocks import mlp as mlp_mod

    torch.manual_seed(3)
    m = GroupedMLP(1, 67, 6, 261, 3)
    pieces = [torch.randn(1, 1, 200, 3), torch.randn(1, 4, 1, 64)]
    m(pieces).square().sum().backward()
    fast = [p.grad.clone() for p in m.parameters()]
    m.zero_grad()
    monkeypatch.setattr(mlp_mod, "baddbmm", torch.baddbmm)
    m(pieces).square().sum().backward()
    for a, p in zip(fast, m.parameters()):
        assert torch.equal(a, p.grad)
