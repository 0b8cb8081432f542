"""Every method builds from its Hydra config (composed in-process) with one interface; a user's own
method plugs in by ``_target_`` only; bad configs and inputs give one clear UserError."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf
from torch import nn

from data_pipelines.errors import UserError
from methods import build_method
from methods.base import MeshMethod
from methods_fixtures import one_thread, single_mesh, sr_batch

pytestmark = pytest.mark.usefixtures("one_thread")
CONF = Path(__file__).resolve().parents[1] / "conf"
ALL = ["sis", "sis_local", "sis_wo_fusion", "lsa_small", "feastnet", "tdeform", "bci"]
SR = {"sis_local", "sis_wo_fusion", "bci"}


def composed(*overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        return compose("config", overrides=list(overrides))


@pytest.fixture(scope="module")
def mesh():
    ctx, x = single_mesh()
    return ctx, x, sr_batch(ctx, x.repeat(2, 1, 1), 200)[0]


@pytest.mark.parametrize("name", ALL)
def test_builds_from_config_with_one_interface(mesh, name):
    ctx, x, srb = mesh
    cfg = composed(f"method={name}", "params.budget=16000")
    m = instantiate(cfg.method, context=ctx, _recursive_=False)      # exactly as the harness does
    assert isinstance(m, MeshMethod) and isinstance(m.continuous, bool)
    assert m.method_name == name
    batch = srb if name in SR else {"x": x.repeat(2, 1, 1)}
    with torch.no_grad():
        y = m.decode(m.encode(batch))
    assert y.shape == (2, ctx.n_vertices, 3)
    dec, tot = m.decoder_parameters(), m.total_parameters()
    assert 0 <= dec <= tot == sum(p.numel() for p in m.parameters())
    if name in ("sis", "lsa_small", "feastnet", "tdeform"):
        assert m.budget_target == 16000 and abs(dec - 16000) <= 160
    assert set(m.no_weight_decay()) <= {n for n, _ in m.named_parameters()}


def test_config_variants_are_keys(mesh):
    ctx, _, _ = mesh
    wo = build_method(composed("method=sis_wo_fusion", "params.budget=16000").method, ctx)
    loc = build_method(composed("method=sis_local", "method.fusion=none", "params.budget=16000").method, ctx)
    assert wo.fusion == loc.fusion == "none" and wo.decoder_parameters() == loc.decoder_parameters()
    assert build_method(composed("method=tdeform", "method.base=mean_direct", "params.budget=16000").method, ctx).base == "mean_direct"
    s2 = build_method(composed("method=sis", "method.fourier_scale=2pi", "params.budget=16000").method, ctx)
    assert s2.scale == pytest.approx(2 * torch.pi)
    q = build_method(composed("method=sis", "profile=quick").method, ctx)
    assert q.budget_target == round(378_000 * 0.125)                   # quick: 1/8 of the paper


class ConstantMethod(MeshMethod):
    """A user's method defined outside methods/: a learned per-vertex offset of the template."""

    continuous = False

    def __init__(self, context, name: str = "constant", scale: float = 1.0):
        super().__init__(context, name)
        self.offset = nn.Parameter(torch.zeros(context.n_vertices, 3))
        self.scale = scale

    def encode(self, batch):
        return batch["x"].shape[0]

    def decode(self, code, query=None):
        return (self.scale * self.offset).expand(code, -1, -1)


def test_user_method_plugs_in_by_target(mesh, tmp_path):
    ctx, x, _ = mesh
    (tmp_path / "method").mkdir()
    (tmp_path / "method" / "constant.yaml").write_text(
        f"_target_: {__name__}.ConstantMethod\nname: constant\nscale: 2.0\n")
    cfg = composed("method=constant", f"hydra.searchpath=[file://{tmp_path}]")
    m = instantiate(cfg.method, context=ctx, _recursive_=False)
    assert isinstance(m, ConstantMethod) and m.scale == 2.0
    assert m({"x": x}).shape == x.shape and m.decoder_parameters() == m.total_parameters() == ctx.n_vertices * 3


class Raising(nn.Module):
    def __init__(self, context):
        super().__init__()
        raise ValueError("bad width")


def test_bad_configs_and_inputs(mesh):
    ctx, x, _ = mesh
    with pytest.raises(UserError, match="unknown method"):
        build_method(OmegaConf.create({"_target_": "methods.nope.Nope"}), ctx)
    with pytest.raises(UserError, match="3 parts"):
        build_method(composed("method=sis", "method.depths=[5,3]", "method.widths=[32,8]").method, ctx)
    with pytest.raises(UserError, match="smallest possible"):
        build_method(composed("method=lsa_small", "params.budget=1000").method, ctx)
    with pytest.raises(UserError, match="fourier_scale"):
        build_method(composed("method=sis", "method.fourier_scale=e").method, ctx)
    # errors raised while building a method: the key it does not take, or the exception and its line
    with pytest.raises(UserError, match=r"method\.hiden: not a parameter of .*ConstantMethod"):
        build_method(OmegaConf.create({"_target_": f"{__name__}.ConstantMethod", "hiden": 3}), ctx)
    with pytest.raises(UserError, match=r"building .*Raising.* failed: ValueError: bad width \(raised at "
                                        r"test_methods_config.py:\d+, in __init__\)"):
        build_method(OmegaConf.create({"_target_": f"{__name__}.Raising"}), ctx)
    m = build_method(composed("method=sis", "params.budget=16000").method, ctx)
    with pytest.raises(UserError, match="NaN"):
        m({"x": x * float("nan")})
