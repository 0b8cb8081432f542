"""CUDA correctness (issue 13), marker ``cuda``: skipped where no CUDA device is present.

    pytest -m cuda tests/test_cuda.py                          # on a GPU machine
    SISBENCH_ACCEL=cpu pytest -m cuda tests/test_cuda.py       # dry run: the CPU stands in for the GPU

Every test builds the same model (same seed, same weights) and the same batch on the CPU and on the
accelerator and compares: each method's forward and gradients, the sparse down/up-sampling
products, the super-resolution point-location tensors, bf16 autocast against fp32 on the device,
and the training loop for a few steps (``benchmarks.train`` with ``train.device``), deterministic
under ``train.deterministic`` and evaluable on the CPU from its checkpoint. The dry run checks the
tests themselves (``benchmarks/gpu/check.sh`` runs them on the GPU in one prepared script).
"""
from __future__ import annotations

import copy
import os

import numpy as np
import pytest
import torch

from bench_helpers import compose_cfg, strip_s
from reliability_helpers import face_run_data


# cuBLAS reads its workspace configuration once, at its first call: set it before any test runs a CUDA
# matmul, so that the deterministic-training test below gets deterministic cuBLAS (benchmarks.runtime
# sets the same value, but only when a run starts)
os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")


def _accelerator() -> torch.device | None:
    forced = os.environ.get("SISBENCH_ACCEL")
    if forced:
        return torch.device(forced)
    return torch.device("cuda") if torch.cuda.is_available() else None


ACCEL = _accelerator()
pytestmark = [pytest.mark.cuda,
              pytest.mark.skipif(ACCEL is None, reason="no CUDA device (SISBENCH_ACCEL=cpu runs these on the CPU)")]
CPU = torch.device("cpu")
METHODS = [("sis", "reconstruction"), ("tdeform", "reconstruction"), ("lsa_small", "reconstruction"),
           ("feastnet", "reconstruction"), ("sis_local", "super_resolution"), ("sis_wo_fusion", "super_resolution"),
           ("bci", "super_resolution")]
# fp32 on both devices; cuBLAS may sum in another order: agreement relative to the output's scale
RTOL = 1e-4


@pytest.fixture(scope="module")
def data():
    return face_run_data()


@pytest.fixture(autouse=True)
def _fp32_matmuls():
    """Full fp32 matmuls on the GPU (no TF32), restored afterwards: the comparison is fp32 vs fp32."""
    if ACCEL is None or ACCEL.type != "cuda":
        yield
        return
    old = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = False
    yield
    torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = old


def _cfg(method: str, task: str, *extra: str):
    return compose_cfg(["profile=test", f"method={method}", f"task={task}", *extra])


def _pair(data, cfg, n: int = 4, seed: int = 0):
    """The same model and batch on the CPU and on the accelerator."""
    from benchmarks.batches import BatchMaker, actual_points
    from benchmarks.evaluate import build_model

    torch.manual_seed(seed)
    model, _ = build_model(cfg, data)
    on_acc = copy.deepcopy(model).to(ACCEL)
    X = np.asarray(data.splits["train"][:n])
    batches = []
    for dev in (CPU, ACCEL):
        bm = BatchMaker(data, cfg, dev)
        pts = actual_points(int(cfg.task.points), data) if bm.sr else None
        batches.append(bm.make(X, np.random.default_rng(seed) if bm.sr else None, pts))
    return model, batches[0], on_acc, batches[1]


def _close(a: torch.Tensor, b: torch.Tensor, rtol: float = RTOL, what: str = "") -> None:
    a, b = a.detach().double().cpu(), b.detach().double().cpu()
    assert a.shape == b.shape, what
    scale = float(a.abs().max()) or 1.0
    err = float((a - b).abs().max()) / scale
    assert err <= rtol, f"{what}: max |cpu − accelerator| / max|cpu| = {err:.2e} > {rtol:.0e}"


def _on(t, device) -> bool:
    return not isinstance(t, torch.Tensor) or t.device.type == device.type


@pytest.mark.parametrize("method,task", METHODS, ids=[m for m, _ in METHODS])
def test_forward_and_gradients_match_the_cpu(data, method, task):
    from benchmarks.train import make_loss

    cfg = _cfg(method, task)
    model, b_cpu, acc, b_acc = _pair(data, cfg)
    assert all(p.device.type == ACCEL.type for p in acc.parameters())
    assert all(b.device.type == ACCEL.type for b in acc.buffers())
    y_cpu, y_acc = model(b_cpu), acc(b_acc)
    assert y_acc.device.type == ACCEL.type and y_acc.dtype == torch.float32
    _close(y_cpu, y_acc, what=f"{method} forward")
    if not any(p.requires_grad for p in model.parameters()):
        return                                            # BCI: nothing to train
    losses = []
    for m, b, dev in ((model, b_cpu, CPU), (acc, b_acc, ACCEL)):
        m.zero_grad(set_to_none=True)
        loss = make_loss(cfg, data, dev)(m(b), b.target)
        loss.backward()
        losses.append(loss.item())
    assert losses[1] == pytest.approx(losses[0], rel=1e-4)
    for (name, p), q in zip(model.named_parameters(), acc.parameters()):
        if p.grad is not None:
            _close(p.grad, q.grad, rtol=1e-3, what=f"{method} grad {name}")


def test_sparse_down_and_up_sampling_match_the_cpu(data):
    """The hierarchy's sparse D/U products (methods.blocks.pooling.Resample: index_select + index_add)."""
    from benchmarks.evaluate import build_model

    model, _ = build_model(_cfg("lsa_small", "reconstruction"), data)
    from methods.blocks.pooling import Resample

    layers = [m for m in model.modules() if isinstance(m, Resample)]
    assert layers, "lsa_small has no Resample layers"
    g = torch.Generator().manual_seed(0)
    for layer in layers:
        acc = copy.deepcopy(layer).to(ACCEL)
        for n in (layer.n_in, layer.n_in + 1):           # with and without the dummy vertex
            x = torch.randn(3, n, 5, generator=g, requires_grad=True)
            xa = x.detach().to(ACCEL).requires_grad_(True)
            y, ya = layer(x), acc(xa)
            _close(y, ya, rtol=1e-5, what=f"Resample {layer.n_in}→{layer.n_out}")
            y.square().sum().backward()
            ya.square().sum().backward()
            _close(x.grad, xa.grad, rtol=1e-5, what="Resample backward")


def test_point_location_tensors_live_on_the_device(data):
    cfg = _cfg("sis_local", "super_resolution")
    _, b_cpu, _, b_acc = _pair(data, cfg)
    sr_cpu, sr_acc = b_cpu["sr"], b_acc["sr"]
    fields = [k for k in vars(sr_cpu) if isinstance(getattr(sr_cpu, k), torch.Tensor)]
    assert {"sample_ids", "tri", "bary", "query_ids"} <= set(fields)
    for k in fields:
        a, b = getattr(sr_cpu, k), getattr(sr_acc, k)
        assert b.device.type == ACCEL.type, k
        assert a.dtype == b.dtype and torch.equal(a, b.cpu()), k
    assert _on(b_acc["points_xyz"], ACCEL) and _on(b_acc.target, ACCEL)


@pytest.mark.parametrize("method,task", [("sis", "reconstruction"), ("tdeform", "reconstruction"),
                                         ("sis_local", "super_resolution")], ids=["sis", "tdeform", "sis_local"])
def test_bf16_autocast_on_the_device(data, method, task):
    """bf16 autocast on the accelerator keeps the fp32 path's tolerances of tests/test_perf.py."""
    from benchmarks.fastpath import forward_loss
    from benchmarks.runtime import bf16_native
    from benchmarks.train import make_loss

    native, why = bf16_native(ACCEL)
    if not native and ACCEL.type == "cuda":
        pytest.skip(why)
    cfg = _cfg(method, task)
    _, _, acc, b = _pair(data, cfg, n=8)
    acc.eval()
    with torch.no_grad():
        ref = acc(b).double()
        low = forward_loss(acc, b, lambda p, x: p.sum(), "bf16", ACCEL)[0].double()
    d = (low - ref).abs() / float(ref.std())
    assert float(d.mean()) < 1e-2 and float(d.max()) < 6e-2, (float(d.mean()), float(d.max()))
    acc.train()
    pred, loss = forward_loss(acc, b, make_loss(cfg, data, ACCEL), "bf16", ACCEL)
    assert pred.dtype == torch.float32 and torch.isfinite(loss)
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in acc.parameters() if p.grad is not None)


TRAIN = ["profile=test", "train.epochs=2", "train.steps_per_epoch=2", "eval.dense_max_meshes=4"]


@pytest.mark.parametrize("method,task", [("sis", "reconstruction"), ("lsa_small", "reconstruction"),
                                         ("sis_local", "super_resolution")], ids=["sis", "lsa_small", "sis_local"])
def test_train_loop_on_the_device_is_deterministic_and_evaluates_on_the_cpu(tmp_path, data, method, task):
    import json

    from benchmarks.evaluate import evaluate
    from benchmarks.train import train

    ov = TRAIN + [f"method={method}", f"task={task}", f"train.device={ACCEL.type}", "train.deterministic=true"]
    a = train(compose_cfg(ov, out_dir=tmp_path / "a"), data=data)
    b = train(compose_cfg(ov, out_dir=tmp_path / "b"), data=data)
    assert np.isfinite(a["l2_mm_mean"]) and a["epochs_trained"] == 2
    assert strip_s(a) == strip_s(b), "two deterministic runs on the device differ"
    timing = json.loads((tmp_path / "a" / "timing.json").read_text())
    assert timing["inference"]["device"].startswith(ACCEL.type)
    # the checkpoint written on the device evaluates on the CPU to the same errors
    cpu_ov = [o for o in ov if not o.startswith("train.device=")] + ["train.device=cpu"]
    e = evaluate(compose_cfg(cpu_ov, out_dir=tmp_path / "a"), data=data)
    assert e["l2_mm_mean"] == pytest.approx(a["l2_mm_mean"], rel=1e-4)
