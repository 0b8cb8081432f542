"""benchmarks.perf on tiny sizes (smoke: functions and output layout) and the bf16 fast path's
tolerances against fp32 (the figures themselves are in results/perf.md; no timing thresholds here)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from bench_helpers import REPO, compose_cfg
from benchmarks import perf
from benchmarks.evaluate import build_model
from benchmarks.fastpath import autocast, check_precision, forward_loss
from benchmarks.train import train
from data_pipelines.errors import UserError
from reliability_helpers import face_run_data, one_thread  # noqa: F401

pytestmark = pytest.mark.usefixtures("one_thread")

LAYOUT_METHOD_KEYS = {"samples_per_s", "decoder_params", "points", "dtype", "gemm_fraction", "test_set_inference_s"}


@pytest.fixture(scope="module")
def data():
    return face_run_data()


def test_gemm_and_growth_exponent():
    assert perf.gemm_gflops(rows=512, repeats=2) > 0
    n = np.array([1e3, 5e3, 2e4])
    assert perf.growth_exponent(n, 1e-4 * n ** 1.3) == pytest.approx(1.3)


@pytest.mark.parametrize("method", ["sis", "lsa_small", "sis_local"])
def test_measure_method_smoke(data, method):
    task = "super_resolution" if method == "sis_local" else "reconstruction"
    cfg = compose_cfg(["profile=test", f"method={method}", f"task={task}"])
    r = perf.measure_method(method, data, cfg, batch_size=4, train_steps=1, infer_batches=1, n_test=10,
                            gemm_ref=50.0, warmup_batch=2, local_gemm=method == "sis")
    assert LAYOUT_METHOD_KEYS <= set(r)
    assert r["samples_per_s_fp32"] > 0 and r["samples_per_s_bf16"] > 0 and r["matmul_gflop_per_sample"] > 0
    assert r["points"] == data.n_vertices and r["test_set_inference_s"] > 0
    assert r["dtype"] in ("float32", "bfloat16")
    assert ("gemm_gflops_local" in r) == (method == "sis")
    if method == "lsa_small":
        assert r["gemm_fraction"] is None
    else:
        assert r["gemm_fraction"] == pytest.approx(6 * r["decoder_params"] * r["points"] * r["samples_per_s"] / 50e9)


def test_geometry_and_loader_smoke(tmp_path):
    rows, expo = perf.measure_sphere_map([200, 400])
    assert [r["vertices"] for r in rows] == [200, 400] and all(r["flips"] == 0 for r in rows) and expo is not None
    pl = perf.measure_point_location(n_points=100, n_queries=2000, repeats=1)
    assert pl["faces"] == 196 and pl["queries_per_s"] > 0
    V = perf.fibonacci_sphere(300)
    npy = tmp_path / "train.npy"
    nbytes = perf.write_fake_split(npy, 40, V, chunk=16)
    X = np.load(npy, mmap_mode="r")
    assert X.shape == (40, 300, 3) and X.dtype == np.float32 and nbytes == X.nbytes
    r = perf.loader_child(str(npy), batch_size=8)
    assert r["batches"] == 5 and r["batches_per_s"] > 0 and r["peak_rss_bytes"] >= r["baseline_rss_bytes"] > 0


def test_outputs_layout_and_markdown(tmp_path):
    m = {"samples_per_s": 2.0, "samples_per_s_fp32": 1.0, "samples_per_s_bf16": 2.0, "decoder_params": 10, "points": 5,
         "dtype": "bfloat16", "gemm_fraction": 0.6, "gemm_fraction_fp32": 0.3, "gemm_fraction_bf16": 0.6,
         "gemm_fraction_of_dtype_ceiling": 0.55, "gemm_gflops_local": 40.0,
         "matmul_fraction_fp32": 0.2, "matmul_fraction_bf16": 0.4, "matmul_gflop_per_sample": 1.0,
         "test_set_inference_s": 3.0}
    res = {"environment": perf.environment(), "seconds": 60.0, "gemm_shape": [8, 256, 256], "gemm_gflops": 50.0,
           "gemm_gflops_bf16": 200.0, "n_test": 10, "methods": {k: dict(m) for k in perf.METHODS},
           "settings": {"dataset": "synth_face", "size": "tiny", "batch_size": 4, "train_steps": 1, "conv_train_steps": 1,
                        "infer_batches": 1, "methods": list(perf.METHODS), "precisions": ["fp32", "bf16"]},
           "sphere_map": [{"vertices": 100, "seconds": 0.1, "method": "choi"}], "sphere_map_exponent": 1.2,
           "point_location": {"points": 10, "faces": 16, "queries": 10, "queries_per_s": 1e5},
           "point_location_queries_per_s": 1e5,
           "loader": {"peak_rss_ratio": 1.3, "batches_per_s": 50.0, "meshes": 10, "array_bytes": 2**30,
                      "peak_rss_bytes": 2**30, "baseline_rss_bytes": 2**28, "batches": 3}}
    path = perf.write_outputs(res, tmp_path / "results")
    assert json.loads(path.read_text())["methods"]["sis"]["gemm_fraction"] == 0.6
    md = (tmp_path / "results" / "perf.md").read_text()
    assert "| sis | 10 | 5 | 1 | 2 | 2.00× | 0.30 → 0.60 |" in md and "torch.compile" in md
    # the goals table is this run's numbers with a verdict each, never a claim perf.json does not hold
    assert "| sis fp32 step ≥ 0.7 of the fp32 GEMM ceiling | 0.30 (executed matmul FLOPs: 0.20;" in md
    assert "| sis bf16 step ≥ 0.5 of the bf16 GEMM ceiling | 0.55 (executed matmul FLOPs: 0.40;" in md
    goals = md[md.index("## Goals"):md.index("## Optimisations")]
    assert goals.count("| **not met** |") == 3 and "| whole suite < 8 min on 2 cores | 1.0 min | met |" in goals
    assert goals.count("| met (on executed FLOPs: **not met**) |") == 3     # bf16: 0.55 ≥ 0.5, executed 0.40
    assert "not measured here (this run is not full size, batch 64)" in goals     # tiny, batch 4: no conv verdict


def test_committed_perf_json_layout():
    p = REPO / "results" / "perf.json"
    if not p.is_file():
        pytest.skip("results/perf.json not generated yet (python -m benchmarks.perf)")
    d = json.loads(p.read_text())
    assert d["gemm_gflops"] > 0 and d["point_location_queries_per_s"] > 0
    assert set(perf.METHODS) <= set(d["methods"])
    for name, m in d["methods"].items():
        assert LAYOUT_METHOD_KEYS <= set(m), name
    assert all({"vertices", "seconds"} <= set(r) for r in d["sphere_map"])
    assert {"peak_rss_ratio", "batches_per_s"} <= set(d["loader"])
    assert d["environment"].get("cpu_model")
    rows = d["decode_scaling"]
    assert all({"method", "points", "seconds", "points_per_s", "peak_rss_gib"} <= set(r) for r in rows)
    assert {r["points"] for r in rows} >= {1000, 1_000_000} and set(d["decode_scaling_exponent"]) == {r["method"] for r in rows}
    assert max(r["peak_rss_gib"] for r in rows) < 2.0                 # the memory bound at 10^6 points
    if not (d["environment"]["amx_bf16"] or d["environment"]["avx512_bf16"]):
        assert "bf16_skipped" in d and all("samples_per_s_bf16" not in m for m in d["methods"].values())


def test_decode_scaling_child_smoke():
    rows = perf.decode_child(["sis", "sis_local"], [100, 400], "synth_face", "tiny")
    assert [(r["method"], r["points"]) for r in rows] == [("sis", 100), ("sis", 400), ("sis_local", 100), ("sis_local", 400)]
    assert all(r["seconds"] > 0 and r["peak_rss_gib"] > 0 for r in rows)


def test_precision_option_values():
    assert check_precision("BF16") == "bf16" and check_precision(None) == "fp32"
    with pytest.raises(UserError, match=r"train.precision='fp16': unknown value"):
        check_precision("fp16")


# ------------------------------------------------------------------------ bf16 vs fp32 tolerances
# forward outputs of the same weights and batch: |Δ| / std(fp32 output) ≤ 6e-2 anywhere, ≤ 1e-2 on average

@pytest.mark.parametrize("method", ["sis", "tdeform", "sis_local"])
def test_bf16_forward_and_gradients_match_fp32(data, method):
    from benchmarks.batches import BatchMaker
    from benchmarks.train import make_loss

    task = "super_resolution" if method == "sis_local" else "reconstruction"
    cfg = compose_cfg(["profile=test", f"method={method}", f"task={task}"])
    torch.manual_seed(0)
    model, _ = build_model(cfg, data)
    bm = BatchMaker(data, cfg, torch.device("cpu"))
    batch = bm.make(np.asarray(data.splits["train"][:8]), np.random.default_rng(0), 200 if bm.sr else None)
    model.eval()
    dev = perf.bf16_deviation(model, batch)
    assert dev["mean_abs_over_std"] < 1e-2 and dev["max_abs_over_std"] < 6e-2, dev
    with autocast("bf16"):
        assert model(batch).dtype in (torch.bfloat16, torch.float32)
    # loss and gradients: the loss is computed in fp32 on the prediction; gradients agree in direction
    loss_fn = make_loss(cfg, data, torch.device("cpu"))
    grads = {}
    for p in ("fp32", "bf16"):
        model.zero_grad()
        pred, loss = forward_loss(model, batch, loss_fn, p)
        assert pred.dtype == torch.float32 and loss.dtype == torch.float32
        loss.backward()
        grads[p] = (float(loss.detach()), torch.cat([q.grad.flatten() for q in model.parameters() if q.grad is not None]))
    assert grads["bf16"][0] == pytest.approx(grads["fp32"][0], rel=1e-2)
    cos = torch.nn.functional.cosine_similarity(grads["bf16"][1], grads["fp32"][1], dim=0)
    assert cos > 0.99, float(cos)


@pytest.mark.parametrize("method", ["sis", "tdeform"])
def test_bf16_training_reaches_the_fp32_error(tmp_path, data, method):
    """A short training run in bf16 ends within 10 % of the fp32 run's test error (evaluation is fp32)."""
    ov = ["profile=test", f"method={method}", "train.epochs=3", "train.steps_per_epoch=4", "eval.dense=false"]
    a = train(compose_cfg(ov + ["train.precision=fp32"], out_dir=tmp_path / "fp32"), data=data)
    b = train(compose_cfg(ov + ["train.precision=bf16"], out_dir=tmp_path / "bf16"), data=data)
    assert b["l2_mm_mean"] == pytest.approx(a["l2_mm_mean"], rel=0.10)
    assert b["steps_trained"] == a["steps_trained"] == 12


# ------------------------------------------------------------------------ train.precision=auto

@pytest.fixture
def fresh_precision(monkeypatch):
    from benchmarks import runtime

    monkeypatch.setattr(runtime, "_PRECISION_CACHE", {})
    monkeypatch.setattr(runtime, "_WARNED_BF16", set())
    return runtime


def test_auto_precision_is_fp32_without_native_bf16(fresh_precision, monkeypatch):
    rt = fresh_precision
    monkeypatch.setattr(rt, "cpu_flags", lambda: {"avx2", "fma"})
    monkeypatch.setattr(rt, "bf16_time_ratio", lambda *a, **k: pytest.fail("no GEMM timing needed without bf16 units"))
    r = rt.resolve_precision("auto", "cpu")
    assert r["precision"] == "fp32" and r["native_bf16"] is False and "neither AMX-BF16 nor AVX512-BF16" in r["reason"]


@pytest.mark.parametrize("ratio,expected", [(0.4, "bf16"), (1.3, "fp32")])
def test_auto_precision_with_native_bf16_follows_the_measurement(fresh_precision, monkeypatch, ratio, expected):
    rt = fresh_precision
    monkeypatch.setattr(rt, "cpu_flags", lambda: {"avx2", "amx_bf16"})
    monkeypatch.setattr(rt, "bf16_time_ratio", lambda *a, **k: ratio)
    r = rt.resolve_precision("auto", "cpu")
    assert r["precision"] == expected and r["native_bf16"] is True and r["bf16_over_fp32_time"] == ratio
    assert "AMX-BF16" in r["reason"] and f"{ratio:.2f}×" in r["reason"]


def test_explicit_bf16_without_native_units_warns_once_with_the_ratio(fresh_precision, monkeypatch):
    import warnings

    rt = fresh_precision
    monkeypatch.setattr(rt, "cpu_flags", lambda: {"avx2"})
    monkeypatch.setattr(rt, "bf16_time_ratio", lambda *a, **k: 97.0)
    with pytest.warns(RuntimeWarning, match=r"bf16 GEMM measured 97\.0× slower than fp32"):
        r = rt.resolve_precision("bf16", "cpu")
    assert r["precision"] == "bf16"                      # honoured, only warned about
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert rt.resolve_precision("bf16", "cpu")["precision"] == "bf16"   # once per process


def test_bf16_time_ratio_is_measured():
    from benchmarks.runtime import bf16_time_ratio

    assert bf16_time_ratio(rows=64, k=32, max_bf16_s=0.5) > 0


def test_train_records_the_resolved_precision(tmp_path, data, fresh_precision, monkeypatch):
    monkeypatch.setattr(fresh_precision, "cpu_flags", lambda: {"avx2"})
    ov = ["profile=test", "method=sis", "train.epochs=1", "train.steps_per_epoch=1", "eval.dense=false",
          "train.precision=auto"]
    train(compose_cfg(ov, out_dir=tmp_path / "auto"), data=data)
    t = json.loads((tmp_path / "auto" / "timing.json").read_text())
    assert t["precision"]["requested"] == "auto" and t["precision"]["precision"] == "fp32"
    assert "→ fp32" in t["precision"]["reason"]
