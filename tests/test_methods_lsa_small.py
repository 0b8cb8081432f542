"""LSA-small baseline: shapes, gradients, counts, overfit, non-continuity."""
from __future__ import annotations

import pytest
import torch

from data_pipelines.errors import UserError
from methods.budget import lsa_small_decoder_params
from methods.lsa_small import LSASmall
from methods_fixtures import grads_everywhere, one_thread, overfit, single_mesh

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def mesh():
    return single_mesh()


def test_shapes_gradients_counts(mesh):
    ctx, x = mesh
    torch.manual_seed(0)
    m = LSASmall(ctx, channels=[32, 16, 16, 3])
    assert not m.continuous
    y = m({"x": x.repeat(2, 1, 1)})
    assert y.shape == (2, ctx.n_vertices, 3)
    assert grads_everywhere(m, (y - x).abs().mean()) == []
    assert m.decoder_parameters() == lsa_small_decoder_params(ctx.level_sizes, [32, 16, 16, 3])
    names = {n for n, _ in m.named_parameters()}
    per_vertex, reference = set(m.no_weight_decay("per_vertex")), set(m.no_weight_decay("reference"))
    enc = {n for n in names if n.startswith("encoder.") and n.endswith(".adjweight")}
    assert enc and enc <= per_vertex and enc <= reference            # LSA-Conv's per-vertex matrices
    # SPEC §5: LSA-small's per-vertex coefficients exempt, its shared bases decayed; the reference
    # code (PaiConvSmall: the bank is its `adjweight`) the other way round
    assert per_vertex - enc == {n for n in names if n.endswith(".coefficients")} != set()
    assert reference - enc == {n for n in names if n.startswith("decoder") and n.endswith(".bases")} != set()
    assert set(m.no_weight_decay()) == per_vertex
    with pytest.raises(UserError, match="train.no_decay"):
        m.no_weight_decay("none")
    with pytest.raises(UserError, match="not continuous"):
        m.decode(m.encode({"x": x}), {"part": ctx.part, "sphere": ctx.sphere})
    rows = torch.tensor([3, 1, 4])
    torch.testing.assert_close(m.decode(m.encode({"x": x}), {"ids": rows}), y[:1, rows])


def test_overfits_single_mesh(mesh):
    """150 Adam steps (lr 3e-3, linear decay), channels [32, 16, 16, 3]: measured final L1
    0.0042–0.0077 over 3 seeds (start ≈ 0.22). Threshold 0.015 ≈ 2× the worst seed."""
    ctx, x = mesh
    torch.manual_seed(0)
    first, final = overfit(LSASmall(ctx, channels=[32, 16, 16, 3]), {"x": x}, x, 150)
    assert first > 0.15 and final < 0.015
