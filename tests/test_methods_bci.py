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


@pytest.mark.parametrize("space", ["metric", "input"])
def test_bci_in_metres_when_the_task_does_not_normalise(space):
    """task.normalize=false (the reference variant) hands BCI metres: it must interpolate them as
    they are and answer in metres — the same surface as the normalised run's, converted. (Before the
    fix, metric space de-normalised metres again and divided by a rigid part's ~0 std: 1e15 mm.)"""
    from bench_helpers import compose_cfg
    from benchmarks.batches import BatchMaker, actual_points, paired_inputs
    from benchmarks.evaluate import build_model
    from reliability_helpers import face_run_data

    data = face_run_data()
    X = np.asarray(data.splits["test"][:4])
    out = {}
    for norm in (True, False):
        cfg = compose_cfg(["profile=test", "method=bci", "task=super_resolution", f"method.space={space}",
                           f"task.normalize={str(norm).lower()}"])
        bm = BatchMaker(data, cfg, torch.device("cpu"))
        n = actual_points(int(cfg.task.points), data)
        batch = bm.make(X, None, n, inputs=paired_inputs(bm, 2, "test", np.arange(4), 0, int(cfg.task.points), n))
        assert batch["normalized"] is norm
        model, _ = build_model(cfg, data)
        with torch.no_grad():
            out[norm] = bm.to_metres(model(batch)).double().numpy()
    err_mm = 1000 * np.linalg.norm(out[False] - X, axis=-1).mean()
    assert err_mm < 50, err_mm                                # a face-sized interpolation error, not 1e15
    if space == "metric":                                     # metres interpolated either way: one surface
        np.testing.assert_allclose(out[False], out[True], atol=1e-5)
