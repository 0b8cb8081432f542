"""SIS local (paper Eqs. 5–7): fusion variants, the SIS_w/o ablation, dense decoding, overfit."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from data_pipelines.errors import UserError
from methods.budget import sis_local_params
from methods.sis_local import SISLocal
from methods_fixtures import grads_everywhere, one_thread, overfit, single_mesh, sr_batch

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data():
    ctx, x = single_mesh()
    batch, sampler = sr_batch(ctx, x.repeat(2, 1, 1), 200, subset="per_mesh")
    return ctx, x, batch, sampler


@pytest.mark.parametrize("fusion,dec_in", [("paper", 259 + 40), ("none", 64 + 40), ("mixer", 256 + 40)])
def test_shapes_gradients_counts(data, fusion, dec_in):
    ctx, x, batch, _ = data
    torch.manual_seed(0)
    m = SISLocal(ctx, fusion=fusion, depths=[4, 3, 3], widths=[32, 16, 16])
    assert m.continuous and all(d.in_dim == dec_in for d in m.decoders)
    y = m(batch)
    assert y.shape == (2, ctx.n_vertices, 3) and torch.isfinite(y).all()
    assert grads_everywhere(m, (y - batch["x"]).abs().mean()) == []
    dec, tot = sis_local_params(m.depths, m.widths, m.enc_depths, m.enc_widths, fusion)
    assert (m.decoder_parameters(), m.total_parameters()) == (dec, tot)
    if fusion == "none":
        assert m.method_name == "sis_wo_fusion"


def test_fusion_none_feeds_only_zhat(data):
    """Move z_1, z_2, z_3 so that ẑ = Σ λ_k z_k stays fixed but every z_k − ẑ changes: the
    ablation's output must not move, the paper fusion's must."""
    ctx, x, batch, _ = data
    head = torch.nonzero(ctx.part == 0).squeeze(1)
    Q = len(head)
    lam = torch.tensor([0.5, 0.3, 0.2], dtype=torch.float64)
    query = {"part": ctx.part[head], "sphere": ctx.sphere[head],
             "tri": torch.tensor([0, 1, 2]).expand(2, Q, 3), "bary": lam.expand(2, Q, 3)}
    d = torch.randn(2, 64)
    shift = torch.zeros(2, batch["sr"].sample_ids.shape[1], 64)
    shift[:, 0], shift[:, 1], shift[:, 2] = d, d, -(0.5 + 0.3) * d / 0.2     # Σ λ_k shift_k = 0
    for fusion, moves in (("none", False), ("paper", True)):
        torch.manual_seed(0)
        m = SISLocal(ctx, fusion=fusion, depths=[4, 3, 3], widths=[32, 16, 16])
        with torch.no_grad():
            code = m.encode(batch)
            y0 = m.decode(code, query)
            y1 = m.decode({**code, "z": code["z"] + shift}, query)
        if moves:
            assert (y1 - y0).abs().max() > 1e-3
        else:
            torch.testing.assert_close(y1, y0, rtol=1e-5, atol=1e-6)


def test_dense_decoding_via_sampler_locate(data):
    """Decode at directions that are not template vertices (edge midpoints on the sphere), located
    in the same sample hulls; continuity: a tiny move of the query gives a tiny change."""
    ctx, x, batch, sampler = data
    torch.manual_seed(0)
    m = SISLocal(ctx, depths=[4, 3, 3], widths=[32, 16, 16])
    F = ctx.faces.numpy()
    q = ctx.query_from_faces(np.arange(len(F)), np.full((len(F), 3), 1 / 3))
    s = batch["sr"]
    np_s = type(s)(*(np.asarray(getattr(s, f)) for f in ("sample_ids", "part_offsets", "tri", "bary", "query_ids")))
    loc = sampler.locate_queries(np_s, q["part"].numpy(), q["sphere"].numpy()).to_torch()
    with torch.no_grad():
        code = m.encode(batch)
        y = m.decode(code, {**q, "sr": loc})
        assert y.shape == (2, len(F), 3) and torch.isfinite(y).all()
        s2 = q["sphere"] + 1e-6 * torch.randn_like(q["sphere"])
        s2 = s2 / s2.norm(dim=1, keepdim=True)
        loc2 = sampler.locate_queries(np_s, q["part"].numpy(), s2.numpy()).to_torch()
        y2 = m.decode(code, {"part": q["part"], "sphere": s2, "sr": loc2})
    assert (y2 - y).abs().max() < 1e-3


@pytest.mark.parametrize("fusion,threshold", [("paper", 0.01), ("none", 0.015), ("mixer", 0.01)])
def test_overfits_single_mesh(data, fusion, threshold):
    """Fixed 200-point subset, 150 Adam steps (lr 3e-3, linear decay), 16K-budget widths. Measured
    final L1 over 3 seeds: paper 0.0038–0.0051, none 0.0072–0.0081, mixer 0.0028–0.0041 (start ≈
    0.25). Thresholds ≈ 2× the worst seed."""
    ctx, x, _, _ = data
    batch, _ = sr_batch(ctx, x, 200)
    torch.manual_seed(0)
    first, final = overfit(SISLocal(ctx, fusion=fusion, budget=16000), batch, x, 150)
    assert first > 0.15 and final < threshold


def test_bad_inputs(data):
    ctx, x, batch, _ = data
    with pytest.raises(UserError, match="fusion"):
        SISLocal(ctx, fusion="concat")
    m = SISLocal(ctx, depths=[4, 3, 3], widths=[32, 16, 16])
    bad = dict(batch, points_xyz=batch["points_xyz"].clone())
    bad["points_xyz"][0, 0, 0] = float("nan")
    with pytest.raises(UserError, match="NaN"):
        m(bad)
    with pytest.raises(UserError, match="sr"):
        m({"x": x})
    s = batch["sr"]
    wrong = type(s)(s.sample_ids, torch.tensor([0, s.sample_ids.shape[1]]), s.tri, s.bary, s.query_ids)
    with pytest.raises(UserError, match="part_offsets"):
        m(dict(batch, sr=wrong))
