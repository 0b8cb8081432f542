"""Numerical safety: a NaN/Inf loss stops training with a clear message and saves nothing as best;
sphere coordinates stay float64 from the parameterisation until they are Fourier-encoded."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from bench_helpers import TinyMethod, compose_cfg, tiny_data
from benchmarks.rundata import build_context
from benchmarks.runtime import load_checkpoint
from benchmarks.train import TrainingDiverged, train
from data_pipelines.errors import report_user_errors
from reliability_helpers import face_run_data, one_thread  # noqa: F401

pytestmark = pytest.mark.usefixtures("one_thread")


class BlowsUpAt(TinyMethod):
    """Finite until the ``at``-th training forward (1-based), then ``value`` everywhere."""

    def __init__(self, data, at: int, value: float):
        super().__init__(data)
        self.at, self.value, self.calls = at, value, 0

    def forward(self, batch):
        y = super().forward(batch)
        if self.training:
            self.calls += 1
            if self.calls >= self.at:
                return y * self.value
        return y


# (an Inf prediction gives inf − inf = NaN in the Laplacian term: the Inf case trains with L1 only)
@pytest.mark.parametrize("value,word,lap", [(float("inf"), "inf", "off"), (float("nan"), "nan", "uniform_l1")])
def test_non_finite_loss_in_a_later_epoch_keeps_the_earlier_best(tmp_path, value, word, lap, capsys):
    data = tiny_data()
    base = ["profile=test", "train.epochs=3", "train.steps_per_epoch=2", f"train.laplacian={lap}"]
    cfg = compose_cfg(base, out_dir=tmp_path)
    build = lambda c, d: BlowsUpAt(d, at=4, value=value)      # step 2 of epoch 2
    with pytest.raises(TrainingDiverged, match=rf"training diverged: loss is {word} at epoch 2, step 2 "
                                               r"\(train.lr=0.001\); nothing was saved for this epoch"):
        train(cfg, data=data, build_method=build)
    best = load_checkpoint(tmp_path / "checkpoints" / "best.pt")
    assert best["epoch"] == 1 and np.isfinite(best["val_l2_mm"])
    assert all(torch.isfinite(v).all() for v in best["model"].values())
    assert load_checkpoint(tmp_path / "checkpoints" / "last.pt")["epoch"] == 1
    assert not (tmp_path / "metrics.json").exists()
    # through the entry-point wrapper: one line on stderr, exit status 2, no traceback
    cfg2 = compose_cfg(base, out_dir=tmp_path / "cli")
    with pytest.raises(SystemExit) as exc:
        report_user_errors(train)(cfg2, data=data, build_method=lambda c, d: BlowsUpAt(d, at=2, value=value))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: training diverged: loss is {word} at epoch 1, step 2") and "Traceback" not in err
    assert not (tmp_path / "cli" / "checkpoints" / "best.pt").exists()


def test_sphere_coordinates_stay_float64_until_fourier_encoded(monkeypatch):
    import methods.blocks.fourier as fourier
    from hydra.utils import instantiate
    from methods.blocks.fourier import fourier_features, theta_phi

    data = face_run_data()
    assert data.sphere.dtype == np.float64 and data.theta_phi.dtype == np.float64
    ctx = build_context(data, compose_cfg(["profile=test"]))
    assert ctx.sphere.dtype == torch.float64
    seen = []
    real = fourier.theta_phi
    monkeypatch.setattr(fourier, "theta_phi", lambda s: (seen.append(s.dtype), real(s))[1])
    model = instantiate(compose_cfg(["profile=test", "method=sis"]).method, _partial_=True, _recursive_=False)(context=ctx)
    x = torch.as_tensor((data.splits["test"][:2] - data.mean) / data.std)
    q = ctx.query_from_faces(np.arange(5), np.full((5, 3), 1 / 3))
    assert q["sphere"].dtype == torch.float64
    with torch.autocast("cpu", dtype=torch.bfloat16):          # the bf16 fast path does not touch them
        model.decode(model.encode({"x": x}), q)
    assert seen and all(d == torch.float64 for d in seen), seen
    # the float64 path matters: at the top frequency (s·2^9) float32 angles are off by ~1e-3 rad
    s64 = ctx.sphere
    exact = fourier_features(theta_phi(s64), 10, np.pi, dtype=torch.float64)
    ours = model.gamma_template.double()
    via32 = fourier_features(theta_phi(s64.float()).float().double(), 10, np.pi, dtype=torch.float64)
    assert (ours - exact).abs().max() < 1e-6                     # only the final float32 rounding
    assert (via32 - exact).abs().max() > 1e-5


def test_sampler_and_sr_weights_are_float64():
    from data_pipelines.sampling import SuperResolutionSampler

    data = face_run_data()
    s = SuperResolutionSampler(data.part, data.sphere.astype(np.float32)).sample(60, 2, np.random.default_rng(0))
    assert s.bary.dtype == np.float64 and s.to_torch().bary.dtype == torch.float64
