"""Performance suite (issue 5): throughput of every stage, each beside a reference measured in the
same process.

    python -m benchmarks.perf [--size full] [--batch 64] [--train-steps 2] [--out results]

Writes ``<out>/perf.json`` and ``<out>/perf.md`` and prints the JSON path as the last line of
stdout, with a progress line per stage on stderr. On 2 CPU cores the default run takes < 8 minutes (a
fixed number of batches, not epochs; bf16 steps are timed only where the CPU has native bf16 —
AMX-BF16 / AVX512-BF16 — emulated bf16 measured 50–100× slower than fp32; ``--force-bf16`` times them anyway).
Measured, in this order:

* ``gemm_gflops`` — torch fp32 dense matmul rate at the MLP decoders' shape (batch·V × 256 @
  256 × 256): the ceiling every MLP figure is compared with (also re-measured beside each method:
  ``gemm_gflops_local``, and in bf16: ``gemm_gflops_bf16``);
* per method (``sis``, ``tdeform``, ``lsa_small``, ``feastnet``, ``sis_local``) at the dataset's
  ``size`` (``full``: the COMA-sized synth_face template, its sphere map and hierarchy built here,
  batches of real generator meshes): training-step throughput (forward + backward + Adam, exactly
  ``benchmarks.train``'s step through ``benchmarks.fastpath.forward_loss``) for every
  ``train.precision`` measured, interleaved step by step; ``gemm_fraction`` = 6 · decoder_params ·
  points · samples_per_s / (gemm_gflops · 1e9) (MLP decoders); ``matmul_fraction`` — the same with
  the matmul FLOPs actually executed (``torch.utils.flop_counter``); and ``test_set_inference_s``
  (fp32, no_grad, batches of 64: median per-batch time × test-set size / 64);
* ``decode_scaling`` — in a fresh process, ``methods.decode.decode_chunked`` of ``sis`` and
  ``sis_local`` on one mesh at 10^3 … 10^6 random sphere points: seconds, points/s and peak RSS per
  point count, and ``decode_scaling_exponent`` (fitted growth of the seconds) per method;
* ``sphere_map`` — ``data_pipelines.spherical.spherical_map`` seconds on closed ellipsoids of ~1k,
  5k, 20k, 50k vertices and the fitted growth exponent;
* ``point_location_queries_per_s`` — ``data_pipelines.sampling.locate`` with 10^5 queries in the
  spherical Delaunay triangulation of 1,000 points;
* ``loader`` — a fake full-size prepared ``train.npy`` (written with ``open_memmap``) iterated in a
  fresh subprocess exactly as training reads it (memory-mapped, shuffled batches, BatchMaker):
  peak RSS / array size and batches/s delivered, against the batches/s SIS training consumes.

Timing numbers on a shared machine are noisy: compare only figures of one run (ratios), never
absolute thresholds.
"""
from __future__ import annotations

if __name__ == "__main__":   # before torch: glibc reads malloc tunables only at start (benchmarks/allocator.py)
    from benchmarks.allocator import reexec_tuned

    reexec_tuned()

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from benchmarks import allocator
from data_pipelines.errors import UserError, report_user_errors
from data_pipelines.mesh_io import atomic_path, save_json

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"
METHODS = ("sis", "tdeform", "lsa_small", "feastnet", "sis_local")
MLP_METHODS = ("sis", "tdeform", "sis_local")
SR_METHODS = ("sis_local", "sis_wo_fusion", "bci")


def log(msg: str) -> None:
    print(f"[perf {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------ gemm


def synchronize(device: torch.device | str = "cpu") -> None:
    """Wait for the device's queued kernels (CUDA launches are asynchronous; a no-op on CPU)."""
    dev = torch.device(device)
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def gemm_gflops(rows: int = 64 * 5023, k: int = 256, n: int = 256, dtype: torch.dtype = torch.float32,
                repeats: int = 5, warmup: int = 1, seed: int = 0, device: torch.device | str = "cpu") -> float:
    """Median GFLOP/s of ``(rows × k) @ (k × n)`` (2·rows·k·n flops per product) on ``device``."""
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(rows, k, generator=g).to(device=device, dtype=dtype)
    b = torch.randn(k, n, generator=g).to(device=device, dtype=dtype)
    # zeros, not empty: the product's first write into untouched pages would time page faults, not the GEMM
    # (measured, glibc defaults, 1 thread: first product into a fresh `empty` buffer +38 %)
    out = torch.zeros(rows, n, dtype=dtype, device=device)
    for _ in range(warmup):
        torch.matmul(a, b, out=out)
    times = []
    for _ in range(repeats):
        synchronize(device)
        t0 = time.perf_counter()
        torch.matmul(a, b, out=out)
        synchronize(device)
        times.append(time.perf_counter() - t0)
    return 2.0 * rows * k * n / statistics.median(times) / 1e9


# ------------------------------------------------------------------------------------ data


def compose(overrides: Sequence[str] = ()):
    from hydra import compose as hcompose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(str(CONF), version_base=None):
        return hcompose("config", overrides=list(overrides))


def template_data(dataset: str = "synth_face", size: str = "full", seed: int = 0, n_frames: int = 96):
    """(RunData, generator, n_test): the procedural template at ``size`` with its sphere map and
    hierarchy built here, stats from ``n_frames`` generator meshes, splits holding those meshes
    (train = all of them; val/test = the first 16) and the test-set size of the prepared dataset."""
    from benchmarks.rundata import NOMINAL_VERTICES, RunData
    from data_pipelines.hierarchy import build_hierarchy
    from data_pipelines.parameterize import parameterize
    from data_pipelines.splits import runs_test
    from data_pipelines.synthetic import generate

    t0 = time.perf_counter()
    gen = generate(dataset, size, seed)
    V = np.array(gen.template_V, dtype=np.float64)
    F = np.array(gen.F, dtype=np.int64)
    p = parameterize(V, F, gen.labels, gen.part_names or None)
    h = build_hierarchy(V, F)
    ids = np.linspace(0, len(gen) - 1, n_frames).round().astype(np.int64)
    X = gen.frames(ids)
    mean = X.mean(0).astype(np.float32)
    std = X.std(0).astype(np.float32)
    std[std == 0] = 1
    n_test = int(runs_test(gen.frame_sequence, gen.frame_index, seed).sum())
    family = "body" if "body" in dataset else "face"
    data = RunData(name=dataset, template_V=V, F=F, splits={"train": X, "val": X[:16], "test": X[:16]},
                   mean=mean, std=std, part=p.part, sphere=p.sphere, theta_phi=p.theta_phi, hierarchy=h,
                   labels=gen.labels, nominal_vertices=NOMINAL_VERTICES[family], synthetic=False)
    log(f"{dataset}-{size}: {len(V)} vertices, {len(p.quality)} parts, hierarchy {h.vertices}, "
        f"{len(gen)} meshes ({n_test} test) in {time.perf_counter() - t0:.1f} s")
    return data, gen, n_test


def method_cfg(method: str, dataset: str = "synth_face", size: str = "full", budget_scale: float | None = None):
    task = "super_resolution" if method in SR_METHODS else "reconstruction"
    ov = [f"dataset={dataset}", f"dataset.size={size}", "profile=paper", f"method={method}", f"task={task}"]
    if budget_scale is not None:
        ov.append(f"params.budget_scale={budget_scale}")
    return compose(ov)


# ------------------------------------------------------------------------------------ methods


def _median(xs: Sequence[float]) -> float:
    return float(statistics.median(xs))


def count_matmul_flops(fn: Callable[[], Any]) -> int:
    """Matmul-class FLOPs executed by ``fn()`` (torch.utils.flop_counter; forward and backward)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as fc:
        fn()
    return int(fc.get_total_flops())


def query_points(model, batch: dict) -> int:
    """Decoded points per sample (template vertices; SR: the queries)."""
    if "sr" in batch:
        return int(batch["sr"].query_ids.shape[0])
    from benchmarks.batches import target_of

    return int(target_of(batch).shape[1])


def measure_method(method: str, data, cfg, *, batch_size: int = 64, train_steps: int = 2,
                   infer_batches: int = 2, precisions: Sequence[str] = ("fp32", "bf16"), n_test: int | None = None,
                   gemm_ref: float | None = None, warmup_batch: int = 8, seed: int = 0,
                   local_gemm: bool = True, gemm_ref_bf16: float | None = None,
                   device: torch.device | str = "cpu", model: torch.nn.Module | None = None) -> dict[str, Any]:
    """Training-step and inference throughput of one method (see the module docstring), on ``device``
    (every timed interval ends with a device synchronisation, so CUDA's asynchronous launches are
    counted; benchmarks.perf_gpu). ``model``: one built from (cfg, data) already (it takes the timed
    optimiser steps); default a fresh one, seeded by ``seed``."""
    from benchmarks.batches import BatchMaker, actual_points
    from benchmarks.evaluate import build_model, param_counts
    from benchmarks.fastpath import check_precision, forward_loss
    from benchmarks.train import make_loss, param_groups

    precisions = [check_precision(p) for p in precisions]
    device = torch.device(device)
    if model is None:
        torch.manual_seed(seed)
        model, _ = build_model(cfg, data)
    model = model.to(device)
    counts = param_counts(model)
    bm = BatchMaker(data, cfg, device)
    n_pts = actual_points(int(cfg.task.points), data) if bm.sr else None
    X = np.asarray(data.splits["train"])
    rng = np.random.default_rng(seed)

    def batch_of(n: int, key: int) -> dict:
        idx = rng.choice(len(X), size=n, replace=n > len(X))
        return bm.make(X[idx], np.random.default_rng([seed, key]) if bm.sr else None, n_pts)

    big, small = batch_of(batch_size, 1), batch_of(min(warmup_batch, batch_size), 2)
    loss_fn = make_loss(cfg, data, device)
    opt = torch.optim.Adam(param_groups(model, float(cfg.train.weight_decay)), lr=float(cfg.train.lr))

    def step(batch, precision):
        _, loss = forward_loss(model, batch, loss_fn, precision, device)
        if not torch.isfinite(loss):
            raise RuntimeError(f"{method}: non-finite loss in the perf step")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    out: dict[str, Any] = {"decoder_params": counts["decoder_params"], "total_params": counts["total_params"],
                           "points": query_points(model, big), "batch_size": batch_size,
                           "train_steps_timed": train_steps, "task": str(cfg.task.name)}
    gemm_rows = batch_size * data.n_vertices
    local: list[float] = []
    # matmul FLOPs actually executed per sample (forward + backward), counted on a small batch
    model.train()
    flops = count_matmul_flops(lambda: step(small, "fp32"))
    out["matmul_gflop_per_sample"] = flops / len(small.target) / 1e9
    model.train()
    model.zero_grad(set_to_none=True)
    for p in precisions:
        step(small, p)                      # warm-up (Adam state, autocast caches) …
        step(big, p)                        # … and at full size: the first full-size steps grow the heap
                                            # (first-touch page faults, once per process; benchmarks/allocator.py)
    times: dict[str, list[float]] = {p: [] for p in precisions}
    for _ in range(train_steps):            # interleaved: every precision sees the same machine load
        if local_gemm:                      # … and so does the GEMM reference (one product per round)
            local.append(gemm_gflops(gemm_rows, repeats=1, warmup=0 if local else 1, device=device))
        for p in precisions:
            synchronize(device)
            t0 = time.perf_counter()
            step(big, p)
            synchronize(device)
            times[p].append(time.perf_counter() - t0)
    if local:
        out["gemm_gflops_interleaved"] = [round(g, 2) for g in local]
        out["gemm_gflops_local"] = _median(local)
    sps = {p: batch_size / _median(times[p]) for p in precisions}
    best = max(precisions, key=lambda p: sps[p])
    out["step_s"] = {p: [round(t, 4) for t in times[p]] for p in precisions}
    for p in precisions:
        out[f"samples_per_s_{p}"] = sps[p]
    out["samples_per_s"] = sps[best]
    out["dtype"] = "bfloat16" if best == "bf16" else "float32"
    out["precision"] = best
    ref = gemm_ref or out.get("gemm_gflops_local")
    mlp = method in MLP_METHODS
    for p in precisions:
        if mlp and ref:
            out[f"gemm_fraction_{p}"] = 6.0 * out["decoder_params"] * out["points"] * sps[p] / (ref * 1e9)
        out[f"matmul_fraction_{p}"] = out["matmul_gflop_per_sample"] * sps[p] / ref if ref else None
    out["gemm_fraction"] = out.get(f"gemm_fraction_{best}") if mlp else None
    # gemm_fraction divides by the fp32 ceiling (as specified) even for a bf16 step, so it can pass 1;
    # this one divides by the ceiling of the dtype the step used
    dtype_ref = gemm_ref_bf16 if best == "bf16" and gemm_ref_bf16 else ref
    out["gemm_fraction_of_dtype_ceiling"] = (6.0 * out["decoder_params"] * out["points"] * sps[best] / (dtype_ref * 1e9)
                                            if mlp and dtype_ref else None)
    out["matmul_fraction"] = out[f"matmul_fraction_{best}"]
    if out.get("gemm_gflops_local"):
        g = out["gemm_gflops_local"] * 1e9
        for p in precisions:
            if mlp:
                out[f"gemm_fraction_local_{p}"] = 6.0 * out["decoder_params"] * out["points"] * sps[p] / g
            out[f"matmul_fraction_local_{p}"] = out["matmul_gflop_per_sample"] * 1e9 * sps[p] / g
        out["gemm_fraction_local"] = out.get(f"gemm_fraction_local_{best}")
    # inference, fp32, no_grad (Table I's time column; benchmarks.timing's protocol on fewer batches)
    model.eval()
    with torch.no_grad():
        model(small)
        inf = []
        for _ in range(infer_batches):
            synchronize(device)
            t0 = time.perf_counter()
            model(big)
            synchronize(device)
            inf.append(time.perf_counter() - t0)
    per_batch = _median(inf)
    out["inference_batch_s"] = [round(t, 4) for t in inf]
    if n_test:
        out["n_test"] = int(n_test)
        out["test_set_inference_s"] = per_batch * n_test / batch_size
    return out


def bf16_deviation(model, batch: dict) -> dict[str, float]:
    """fp32 vs bf16-autocast forward of the same model and batch: error relative to the output's std."""
    from benchmarks.fastpath import autocast

    with torch.no_grad():
        ref = model(batch).double()
        with autocast("bf16"):
            low = model(batch).double()
    scale = float(ref.std())
    d = (low - ref).abs()
    return {"max_abs_over_std": float(d.max()) / scale, "mean_abs_over_std": float(d.mean()) / scale}


# ------------------------------------------------------------------------------------ geometry


def fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    phi = np.pi * (1 + 5 ** 0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)


def ellipsoid(n: int, radii=(0.10, 0.08, 0.06)) -> tuple[np.ndarray, np.ndarray]:
    """Closed, outward-oriented ellipsoid with ``n`` vertices (convex hull of a Fibonacci sphere)."""
    from data_pipelines.sampling import hull_triangulation

    S = fibonacci_sphere(n)
    F = hull_triangulation(S)
    return S * np.asarray(radii), F


def measure_sphere_map(sizes: Sequence[int] = (1000, 5000, 20000, 50000)) -> tuple[list[dict], float | None]:
    from data_pipelines.spherical import map_quality, spherical_map

    rows = []
    for n in sizes:
        V, F = ellipsoid(int(n))
        m = spherical_map(V, F)
        q = map_quality(V, F, m.sphere)
        rows.append({"vertices": int(len(V)), "faces": int(len(F)), "seconds": float(m.seconds), "method": m.method,
                     "flips": int(q["flips"])})
        log(f"sphere map {len(V)} vertices: {m.seconds:.2f} s ({m.method})")
    return rows, growth_exponent([r["vertices"] for r in rows], [r["seconds"] for r in rows])


def same_method_exponent(rows: list[dict]) -> float | None:
    """Growth exponent over the sizes mapped by the same method as the largest one (on ≤ 2,000
    vertices ``spherical_map`` also runs the cMCF comparison, which bends the all-sizes fit)."""
    if not rows:
        return None
    fam = rows[-1]["method"].split("+")[0]
    sel = [r for r in rows if r["method"].split("+")[0] == fam]
    return growth_exponent([r["vertices"] for r in sel], [r["seconds"] for r in sel])


def growth_exponent(n: Sequence[float], seconds: Sequence[float]) -> float | None:
    """Least-squares slope of log(seconds) against log(n)."""
    if len(n) < 2:
        return None
    return float(np.polyfit(np.log(np.asarray(n, float)), np.log(np.asarray(seconds, float)), 1)[0])


def measure_point_location(n_points: int = 1000, n_queries: int = 100_000, repeats: int = 3, seed: int = 0) -> dict:
    from data_pipelines.sampling import hull_triangulation, locate

    rng = np.random.default_rng(seed)
    P = rng.standard_normal((n_points, 3))
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    F = hull_triangulation(P)
    Q = rng.standard_normal((n_queries, 3))
    Q /= np.linalg.norm(Q, axis=1, keepdims=True)
    locate(P, F, Q[:1000])
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fid, bary = locate(P, F, Q)
        times.append(time.perf_counter() - t0)
    if not (np.all(bary >= -1e-9) and np.allclose(bary.sum(1), 1.0)):
        raise RuntimeError("point location returned weights outside the triangle")
    return {"points": n_points, "faces": int(len(F)), "queries": n_queries, "seconds": _median(times),
            "queries_per_s": n_queries / _median(times)}


# ------------------------------------------------------------------------------------ loader


def write_fake_split(path: Path, n: int, template_V: np.ndarray, chunk: int = 512) -> int:
    """A prepared-format (n, V, 3) float32 ``.npy`` written chunk by chunk with ``open_memmap``."""
    V = np.asarray(template_V, dtype=np.float32)
    arr = np.lib.format.open_memmap(path, mode="w+", dtype="<f4", shape=(n, len(V), 3))
    for a in range(0, n, chunk):
        k = min(chunk, n - a)
        s = (1.0 + 0.01 * np.sin(np.arange(a, a + k, dtype=np.float32)))[:, None, None]
        arr[a:a + k] = V[None] * s
    arr.flush()
    nbytes = int(arr.nbytes)
    del arr
    return nbytes


def loader_child(npy: str, batch_size: int = 64, max_batches: int | None = None, seed: int = 0) -> dict:
    """Iterate ``npy`` as ``benchmarks.train`` does (memmap, shuffled batches, BatchMaker); runs in a
    fresh process so that ``ru_maxrss`` is this loop's peak."""
    from omegaconf import OmegaConf

    from benchmarks.batches import BatchMaker
    from benchmarks.rundata import RunData

    X = np.load(npy, mmap_mode="r")
    N, V = X.shape[:2]
    zeros = np.zeros((V, 3), np.float32)
    data = RunData(name="loader", template_V=np.zeros((V, 3)), F=np.zeros((1, 3), np.int64), splits={"train": X},
                   mean=zeros, std=zeros + 1, part=np.zeros(V, np.int64), sphere=np.zeros((V, 3)),
                   theta_phi=np.zeros((V, 2)))
    cfg = OmegaConf.create({"task": {"name": "reconstruction", "normalize": True}})
    bm = BatchMaker(data, cfg, torch.device("cpu"))
    base = _rss_now()
    perm = np.random.default_rng([seed, 0]).permutation(N)
    steps = math.ceil(N / batch_size) if max_batches is None else min(max_batches, math.ceil(N / batch_size))
    check = 0.0
    t0 = time.perf_counter()
    for s in range(steps):
        idx = perm[s * batch_size:(s + 1) * batch_size]
        b = bm.make(np.asarray(X[idx]))
        check += float(b.target[0, 0, 0])
    dt = time.perf_counter() - t0
    peak = _peak_rss()
    return {"batches": steps, "seconds": dt, "batches_per_s": steps / dt, "peak_rss_bytes": int(peak),
            "baseline_rss_bytes": int(base), "array_bytes": int(X.nbytes), "checksum": check}


def _status_kb(field: str) -> int | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def _peak_rss() -> int:
    """Peak RSS of this process image: VmHWM (``ru_maxrss`` would include the parent's peak before exec)."""
    hwm = _status_kb("VmHWM")
    return hwm if hwm is not None else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _rss_now() -> int:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def measure_loader(template_V: np.ndarray, n_meshes: int, batch_size: int = 64, max_batches: int | None = None,
                   tmp_root: str | None = None) -> dict:
    with tempfile.TemporaryDirectory(prefix="sisbench-perf-", dir=tmp_root) as tmp:
        path = Path(tmp) / "train.npy"
        t0 = time.perf_counter()
        nbytes = write_fake_split(path, n_meshes, template_V)
        log(f"loader: wrote {n_meshes} × {len(template_V)} × 3 float32 ({nbytes / 2**30:.2f} GiB) in "
            f"{time.perf_counter() - t0:.1f} s")
        cmd = [sys.executable, "-m", "benchmarks.perf", "--loader-child", str(path), "--batch", str(batch_size)]
        if max_batches:
            cmd += ["--loader-batches", str(max_batches)]
        env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env, timeout=900)
        if r.returncode != 0:
            raise RuntimeError(f"loader child failed: {r.stderr[-2000:]}")
        res = json.loads(r.stdout.strip().splitlines()[-1])
    res["meshes"] = int(n_meshes)
    res["peak_rss_ratio"] = res["peak_rss_bytes"] / res["array_bytes"]
    res["peak_rss_over_baseline_ratio"] = (res["peak_rss_bytes"] - res["baseline_rss_bytes"]) / res["array_bytes"]
    return res


# ------------------------------------------------------------------------------------ decode scaling

DECODE_POINTS = (1_000, 10_000, 100_000, 1_000_000)


def _reset_peak_rss() -> bool:
    """Reset VmHWM (Linux: ``5`` → /proc/self/clear_refs) so the next peak is this measurement's."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def decode_child(methods: Sequence[str], points: Sequence[int], dataset: str, size: str,
                 memory_gib: float = 2.0, seed: int = 0) -> list[dict]:
    """In a fresh process: one mesh encoded, then decoded at ``points`` random sphere points
    (``methods.decode.random_sphere_query``) with ``decode_chunked``; seconds (best of 2 calls) and the peak RSS of each decode (VmHWM reset before it)."""
    from benchmarks.batches import BatchMaker, actual_points
    from benchmarks.evaluate import build_model
    from methods.decode import decode_chunked, random_sphere_query

    data, _, _ = template_data(dataset, size, seed, n_frames=8)
    X = np.asarray(data.splits["train"][:1])
    rows = []
    for m in methods:
        cfg = method_cfg(m, dataset, size)
        torch.manual_seed(seed)
        model, ctx = build_model(cfg, data)
        model.eval()
        bm = BatchMaker(data, cfg, torch.device("cpu"))
        n_in = actual_points(int(cfg.task.points), data) if bm.sr else None
        batch = bm.make(X, np.random.default_rng([seed, 7]) if bm.sr else None, n_in)

        def query(n: int, key: int) -> tuple[dict, float]:
            q = random_sphere_query(ctx, n, key)
            t0 = time.perf_counter()
            if bm.sr:       # SIS local: locate the points in the hulls of the mesh's input samples
                s = batch["sr"]
                np_s = type(s)(*(np.asarray(getattr(s, f)) for f in ("sample_ids", "part_offsets", "tri", "bary", "query_ids")))
                q["sr"] = bm.sampler.locate_queries(np_s, q["part"].numpy(), q["sphere"].numpy()).to_torch()
            return q, time.perf_counter() - t0

        with torch.no_grad():
            code = model.encode(batch)
            decode_chunked(model, code, query(64, seed + 1)[0])        # warm-up (first-call overheads)
        for n in points:
            q, t_loc = query(int(n), seed)
            times = []
            reset = _reset_peak_rss()
            for _ in range(2):      # best of 2 at every size: a lone call at 10^6 was an outlier
                t0 = time.perf_counter()
                with torch.no_grad():
                    y = decode_chunked(model, code, q, "auto", memory_gib)
                times.append(time.perf_counter() - t0)
            if y.shape != (1, n, 3) or not torch.isfinite(y).all():
                raise RuntimeError(f"{m}: decode of {n} points returned {tuple(y.shape)} / non-finite values")
            sec = min(times)
            rows.append({"method": m, "points": int(n), "seconds": sec, "points_per_s": n / sec,
                         "locate_s": t_loc, "peak_rss_gib": _peak_rss() / 2**30, "peak_reset": reset})
            print(f"[perf decode] {m} {n:>9,} points: {sec:.2f} s (+ locate {t_loc:.2f} s), "
                  f"peak RSS {rows[-1]['peak_rss_gib']:.2f} GiB", file=sys.stderr, flush=True)
            del y, q
    return rows


def measure_decode_scaling(methods: Sequence[str], points: Sequence[int], dataset: str, size: str,
                           memory_gib: float = 2.0) -> tuple[list[dict], dict[str, float | None]]:
    cmd = [sys.executable, "-m", "benchmarks.perf", "--decode-child", ",".join(methods), "--decode-points",
           ",".join(str(p) for p in points), "--dataset", dataset, "--size", size, "--decode-memory-gib", str(memory_gib)]
    # glibc's default allocator, as `benchmarks.export_mesh` has: peak RSS is what this table is for, and the
    # tuned heap keeps fragments (measured: SIS at 10^6 points 1.87 GiB tuned vs ~1 GiB with the defaults)
    env = allocator.system_env()
    env["PYTHONPATH"] = str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=None, text=True, cwd=REPO, env=env, timeout=900)
    if r.returncode != 0:
        raise RuntimeError("decode-scaling child failed (its stderr is above)")
    rows = json.loads(r.stdout.strip().splitlines()[-1])
    return rows, decode_exponents(rows)


def decode_exponents(rows: list[dict], min_points: int = 0) -> dict[str, float | None]:
    """Fitted growth exponent of the decode seconds per method (rows with ≥ ``min_points`` points)."""
    out = {}
    for m in dict.fromkeys(r["method"] for r in rows):
        sel = [r for r in rows if r["method"] == m and r["points"] >= min_points]
        out[m] = growth_exponent([r["points"] for r in sel], [r["seconds"] for r in sel])
    return out


# ------------------------------------------------------------------------------------ suite


def environment() -> dict[str, Any]:
    flags = ""
    try:
        flags = next((line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("flags")), "")
    except OSError:
        pass
    return {"torch": torch.__version__, "numpy": np.__version__, "python": platform.python_version(),
            "threads": torch.get_num_threads(), "cpu_count": os.cpu_count(), "machine": platform.machine(),
            "amx_bf16": "amx_bf16" in flags, "avx512_bf16": "avx512_bf16" in flags,
            "mkldnn_bf16": bool(getattr(torch.backends.mkldnn, "is_available", lambda: False)()),
            **allocator.describe()}


def run_suite(args) -> dict[str, Any]:
    t_start = time.perf_counter()
    res: dict[str, Any] = {"environment": environment(), "machine_note": args.machine_note, "settings": {
        "dataset": args.dataset, "size": args.size, "batch_size": args.batch, "train_steps": args.train_steps,
        "conv_train_steps": args.conv_train_steps,
        "infer_batches": args.infer_batches, "methods": list(args.methods), "precisions": list(args.precisions)}}
    from benchmarks.runtime import bf16_native, cpu_model

    V_full = 5023 if args.size == "full" else None
    n_stages = 1 + len(args.methods) + int(bool(args.decode_methods)) + 3
    stage = iter(range(1, 100))

    def progress(name: str) -> None:
        log(f"stage {next(stage)}/{n_stages}: {name} ({time.perf_counter() - t_start:.0f} s so far)")

    res["environment"]["cpu_model"] = cpu_model()
    native, why = bf16_native("cpu")
    res["bf16_native"], res["bf16_native_reason"] = native, why
    precisions = list(args.precisions)
    if "bf16" in precisions and not native and not args.force_bf16:
        precisions = [p for p in precisions if p != "bf16"]
        res["bf16_skipped"] = (f"{why}: bf16 is emulated here, so bf16 training steps were not timed "
                               "(--force-bf16 times them anyway)")
    res["settings"]["precisions"] = precisions
    n_stages += int(bool(args.deviation and "bf16" in precisions))
    progress("template data and GEMM ceiling")
    data, gen, n_test = template_data(args.dataset, args.size, n_frames=args.frames)
    rows = args.batch * (V_full or data.n_vertices)
    res["gemm_shape"] = [rows, 256, 256]
    res["gemm_gflops"] = gemm_gflops(rows)
    # emulated bf16 runs at ~1 GFLOP/s: measure it on a product 40× smaller (one repeat) not to spend minutes
    res["gemm_gflops_bf16"] = (gemm_gflops(rows, dtype=torch.bfloat16) if native else
                               gemm_gflops(max(rows // 40, 256), dtype=torch.bfloat16, repeats=1))
    log(f"gemm fp32 {res['gemm_gflops']:.1f} GFLOP/s, bf16 {res['gemm_gflops_bf16']:.1f} GFLOP/s")
    if res.get("bf16_skipped"):
        ratio = res["gemm_gflops"] / res["gemm_gflops_bf16"]
        res["bf16_skipped"] = res["bf16_skipped"].replace(
            "emulated here,", f"emulated here (a bf16 GEMM ran {ratio:.0f}× slower than fp32 in this run, on a "
            "40× smaller product),")
        log(f"bf16 steps skipped: {res['bf16_skipped']}")
    res["n_test"] = n_test
    res["methods"] = {}
    for m in args.methods:
        progress(f"training steps and inference of {m}")
        t0 = time.perf_counter()
        cfg = method_cfg(m, args.dataset, args.size, args.budget_scale)
        mlp = m in MLP_METHODS
        precs = precisions if (mlp or not args.mlp_only_bf16) else ["fp32"]
        steps = args.train_steps if mlp else (args.conv_train_steps or args.train_steps)
        r = measure_method(m, data, cfg, batch_size=args.batch, train_steps=steps,
                           infer_batches=args.infer_batches, precisions=precs, n_test=n_test,
                           gemm_ref=res["gemm_gflops"], gemm_ref_bf16=res["gemm_gflops_bf16"])
        r["seconds"] = time.perf_counter() - t0
        res["methods"][m] = r
        log(f"{m}: {r['samples_per_s']:.2f} samples/s ({r['precision']}), gemm_fraction {r.get('gemm_fraction')}, "
            f"inference {r.get('test_set_inference_s', 0):.1f} s ({r['seconds']:.0f} s)")
    if args.deviation and "bf16" not in precisions:
        res["bf16_deviation_skipped"] = "bf16 not timed on this CPU (see bf16_skipped); tests/test_perf.py checks the tolerances"
    elif args.deviation:
        progress("bf16 vs fp32 deviation")
        cfg = method_cfg("sis", args.dataset, args.size, args.budget_scale)
        from benchmarks.batches import BatchMaker
        from benchmarks.evaluate import build_model

        res["bf16_deviation"] = {}
        for m in [x for x in ("sis", "tdeform") if x in args.methods]:
            cfg = method_cfg(m, args.dataset, args.size, args.budget_scale)
            torch.manual_seed(0)
            model, _ = build_model(cfg, data)
            b = BatchMaker(data, cfg, torch.device("cpu")).make(np.asarray(data.splits["train"][:8]))
            res["bf16_deviation"][m] = bf16_deviation(model.eval(), b)
    if args.decode_methods:
        progress(f"decode scaling ({', '.join(args.decode_methods)}; {', '.join(f'{p:,}' for p in args.decode_points)} points)")
        res["decode_scaling"], res["decode_scaling_exponent"] = measure_decode_scaling(
            args.decode_methods, args.decode_points, args.dataset, args.size, args.decode_memory_gib)
        res["decode_scaling_exponent_from_1e4"] = decode_exponents(res["decode_scaling"], 10_000)
        res["decode_memory_gib"] = args.decode_memory_gib
    progress("sphere maps")
    res["sphere_map"], res["sphere_map_exponent"] = measure_sphere_map(args.sphere_sizes)
    res["sphere_map_exponent_same_method"] = same_method_exponent(res["sphere_map"])
    progress("point location")
    res["point_location"] = measure_point_location(n_queries=args.queries)
    res["point_location_queries_per_s"] = res["point_location"]["queries_per_s"]
    progress("loader")
    n_train = args.loader_meshes or int(round(0.9 * len(gen))) - 100
    res["loader"] = measure_loader(data.template_V, n_train, args.batch, args.loader_batches)
    if "sis" in res["methods"]:
        consumed = res["methods"]["sis"]["samples_per_s"] / args.batch
        res["loader"]["consumed_batches_per_s"] = consumed
        res["loader"]["delivered_over_consumed"] = res["loader"]["batches_per_s"] / consumed
    res["seconds"] = time.perf_counter() - t_start
    return res


# ------------------------------------------------------------------------------------ report


def _f(x, fmt="{:.3g}"):
    return "–" if x is None else fmt.format(x)


def render_markdown(res: dict[str, Any], before: dict[str, Any] | None = None) -> str:
    env, st = res["environment"], res["settings"]
    L = ["# Performance (benchmarks.perf)", "",
         f"`python -m benchmarks.perf` — {st['dataset']}-{st['size']}, batch {st['batch_size']}, "
         f"{st['train_steps']} timed training steps per precision for the MLP methods ({st.get('conv_train_steps')} for the mesh-convolution ones), interleaved, after warm-up steps on a batch of 8 and on a full batch (median reported), "
         f"{st['infer_batches']} timed inference batches; torch {env['torch']}, {env['threads']} threads on "
         f"{env['cpu_count']} CPUs of an **{env.get('cpu_model', 'unnamed CPU')}** (AMX-BF16: {env['amx_bf16']}, "
         f"AVX512-BF16: {env.get('avx512_bf16')}); allocator: {env.get('allocator', 'not recorded')} "
         f"(`GLIBC_TUNABLES={env.get('glibc_tunables') or ''}`, benchmarks/allocator.py). "
         f"Whole run: {res['seconds'] / 60:.1f} min.",
         *([""] + [f"**bf16 not timed here**: {res['bf16_skipped']}. The bf16 GEMM rate below was measured on a "
                   "40× smaller product; `train.precision=auto` picks fp32 on this CPU."] if res.get("bf16_skipped") else []),
         *([""] + [f"Note: {res['machine_note']}"] if res.get("machine_note") else []),
         "", "Every figure below was measured in the same process as its reference; the machine is shared and "
         "noisy, so compare ratios within this file, not with other runs.", "",
         f"**GEMM ceiling** (fp32 `{res['gemm_shape'][0]} × 256 @ 256 × 256`): **{res['gemm_gflops']:.1f} GFLOP/s** "
         f"(bf16: {res['gemm_gflops_bf16']:.1f} GFLOP/s).", "",
         "## Training step (forward + backward + Adam), per method", "",
         "`gemm_fraction` = 6 · decoder_params · points · samples/s / GEMM ceiling (MLP decoders; it counts every "
         "decoder parameter for every point, so it over-counts SIS, whose points each go through one part's MLP, "
         "and both SIS and TDeform, whose latent is projected once per mesh); `matmul_fraction` uses the matmul "
         "FLOPs actually executed (torch.utils.flop_counter), so it is comparable across methods.", "",
         "The GEMM rate of this shared machine moves with its load; `gemm_fraction_local` divides by the median "
         "of GEMM products timed between the training steps of the same method (interleaved), the most faithful "
         "reference; `gemm_fraction` divides by the ceiling measured first, as specified — the fp32 ceiling, "
         "also for a bf16 step, so it can exceed 1; `of its dtype's ceiling` divides the step's rate by the GEMM "
         "ceiling of the dtype it ran in (bf16 GEMM for bf16 steps).", "",
         "| method | decoder params | points | samples/s fp32 | samples/s bf16 | bf16 speed-up | "
         "gemm_fraction fp32 → bf16 | gemm_fraction_local fp32 → bf16 (GEMM GFLOP/s beside it) | "
         "gemm_fraction of its dtype's ceiling | matmul_fraction_local fp32 → bf16 | GFLOP/sample | "
         "test-set inference (s, fp32) |",
         "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for m, r in res["methods"].items():
        f32, b16 = r.get("samples_per_s_fp32"), r.get("samples_per_s_bf16")
        sp = (b16 / f32) if (f32 and b16) else None
        L.append(f"| {m} | {r['decoder_params']:,} | {r['points']:,} | {_f(f32)} | {_f(b16)} | {_f(sp, '{:.2f}×')} | "
                 f"{_f(r.get('gemm_fraction_fp32'), '{:.2f}')} → {_f(r.get('gemm_fraction_bf16'), '{:.2f}')} | "
                 f"{_f(r.get('gemm_fraction_local_fp32'), '{:.2f}')} → {_f(r.get('gemm_fraction_local_bf16'), '{:.2f}')} "
                 f"({_f(r.get('gemm_gflops_local'), '{:.0f}')}) | "
                 f"{_f(r.get('gemm_fraction_of_dtype_ceiling'), '{:.2f}')} ({r.get('dtype', '')}) | "
                 f"{_f(r.get('matmul_fraction_local_fp32'), '{:.2f}')} → {_f(r.get('matmul_fraction_local_bf16'), '{:.2f}')} | "
                 f"{r['matmul_gflop_per_sample']:.2f} | {_f(r.get('test_set_inference_s'), '{:.1f}')} |")
    L += ["", f"Test set: {res.get('n_test')} meshes (the prepared {st['dataset']}-{st['size']} split), inference "
          "time = median per-batch time × n_test / batch (fp32, no_grad, as `benchmarks.evaluate`).",
          "Mesh-convolution methods (lsa_small, feastnet): their cost is gathers, per-vertex K×K mixing, "
          "scatter (FeaStConv) and sparse up/down-sampling, not dense matmuls, so `gemm_fraction` does not apply (–), "
          "their `matmul_fraction` is low by construction and bf16 autocast helps them little.", ""]
    if res.get("bf16_deviation"):
        L += ["bf16 autocast vs fp32, same weights and batch (forward, |Δ| / std of the output): " + "; ".join(
            f"{m}: max {d['max_abs_over_std']:.2e}, mean {d['mean_abs_over_std']:.2e}" for m, d in res["bf16_deviation"].items())
            + " (tests/test_perf.py asserts mean < 1e-2, max < 6e-2).", ""]
    if res.get("decode_scaling"):
        L += ["## Arbitrary-resolution decoding (chunked)", "",
              f"One mesh encoded, then decoded at N uniformly random sphere points (parts in proportion to their "
              f"vertex counts) with `methods.decode.decode_chunked` (chunk length from a {res.get('decode_memory_gib', 2):g} GiB "
              "limit), in a fresh process; untrained weights (time and memory do not depend on them); peak RSS of the "
              "whole process during that decode (VmHWM reset before it), with glibc's default allocator (as "
              "`benchmarks.export_mesh`; the training tunables keep a fragmented heap). sis_local: the points are first located in "
              "the hulls of the mesh's 1,000 input samples (`locate s`, not included in `seconds`).", "",
              "| method | points | seconds | points/s | locate s | peak RSS (GiB) |", "|---|---:|---:|---:|---:|---:|"]
        for r in res["decode_scaling"]:
            L.append(f"| {r['method']} | {r['points']:,} | {r['seconds']:.3f} | {r['points_per_s']:,.0f} | "
                     f"{r.get('locate_s', 0):.2f} | {r['peak_rss_gib']:.2f} |")
        L += ["", "Fitted growth of the decode time: " + "; ".join(
            f"{m}: seconds ∝ N^{_f(e, '{:.2f}')}" for m, e in res.get("decode_scaling_exponent", {}).items())
            + " over all point counts; from 10^4 points on (the smallest decodes carry fixed per-call overheads): "
            + "; ".join(f"{m}: N^{_f(e, '{:.2f}')}" for m, e in res.get("decode_scaling_exponent_from_1e4", {}).items())
            + ".", ""]
    L += ["## Sphere map (closed ellipsoids)", "", "| vertices | seconds | method |", "|---:|---:|---|"]
    for r in res["sphere_map"]:
        L.append(f"| {r['vertices']:,} | {r['seconds']:.2f} | {r['method']} |")
    L += ["", f"Fitted growth: seconds ∝ n^{_f(res['sphere_map_exponent'], '{:.2f}')} over all sizes; "
          f"n^{_f(res.get('sphere_map_exponent_same_method'), '{:.2f}')} over the sizes mapped by the same method as the "
          "largest (on ≤ 2,000 vertices `spherical_map` also runs and compares cMCF, so the smallest mesh costs more "
          "than its size suggests).", "",
          "## Point location", "",
          f"{res['point_location']['queries']:,} queries in the spherical Delaunay triangulation of "
          f"{res['point_location']['points']:,} points ({res['point_location']['faces']:,} faces): "
          f"**{res['point_location_queries_per_s']:,.0f} queries/s**.", "",
          "## Data loading", ""]
    ld = res["loader"]
    L += [f"Fake full-size prepared `train.npy` ({ld['meshes']:,} meshes, {ld['array_bytes'] / 2**30:.2f} GiB) iterated "
          f"memory-mapped in shuffled batches through BatchMaker, in a fresh process: peak RSS "
          f"{ld['peak_rss_bytes'] / 2**30:.2f} GiB = **{ld['peak_rss_ratio']:.2f} × the array** (baseline after imports "
          f"{ld['baseline_rss_bytes'] / 2**30:.2f} GiB; the rest is file-backed pages of the memmap, which the kernel can "
          f"drop); {ld['batches']} batches at **{ld['batches_per_s']:.1f} batches/s** delivered"
          + (f" vs {ld['consumed_batches_per_s']:.3f} batches/s consumed by SIS training "
             f"({ld['delivered_over_consumed']:.0f}× headroom)." if "consumed_batches_per_s" in ld else "."), ""]
    L += goals_lines(res)
    L += OPTIMISATION_NOTES
    return "\n".join(L) + "\n"


#: issue 12's goals: fp32 / bf16 step fraction of its dtype's GEMM ceiling (MLP methods), samples/s per
#: GEMM GFLOP/s (mesh convolutions, paper budget, full size, batch 64), decode growth, suite minutes
STEP_GOAL = {"fp32": 0.7, "bf16": 0.5}
CONV_GOAL = {"feastnet": 0.03, "lsa_small": 0.13}
MLP_METHODS = ("sis", "sis_local", "tdeform")


def goals_lines(res: dict[str, Any]) -> list[str]:
    """The goals of the performance issue, each with this run's value and met / not met / not measured
    here (generated from ``res``, so perf.md never claims what perf.json does not hold)."""
    st, methods = res["settings"], res["methods"]
    full64 = st.get("size") == "full" and int(st.get("batch_size", 0)) == 64
    rows = []

    def verdict(x, goal, lower_is_better=False):
        if x is None:
            return "not measured"
        return "met" if (x <= goal if lower_is_better else x >= goal) else "**not met**"

    for prec, goal in STEP_GOAL.items():
        for m in MLP_METHODS:
            r = methods.get(m)
            if r is None:
                continue
            if prec == "bf16" and not r.get("samples_per_s_bf16"):
                rows.append([f"{m} bf16 step ≥ {goal} of the bf16 GEMM ceiling", "–",
                             "not measured here: " + ("bf16 is not native on this CPU" if not res.get("bf16_native")
                                                      else "bf16 not timed")])
                continue
            # fp32 steps are measured against the fp32 ceiling (their dtype's); bf16 ones against the bf16 GEMM
            frac = (r.get("gemm_fraction_fp32") if prec == "fp32" else
                    r.get("gemm_fraction_of_dtype_ceiling") if str(r.get("dtype", "")).startswith("bfloat16") else None)
            mm = r.get(f"matmul_fraction_{prec}")
            rows.append([f"{m} {prec} step ≥ {goal} of the {prec} GEMM ceiling",
                         f"{_f(frac, '{:.2f}')} (executed matmul FLOPs: {_f(mm, '{:.2f}')}; against the GEMMs "
                         f"interleaved with its steps: {_f(r.get(f'gemm_fraction_local_{prec}'), '{:.2f}')})",
                         verdict(frac, goal) + ("" if frac is None or mm is None or (frac >= goal) == (mm >= goal)
                                                else f" (on executed FLOPs: {verdict(mm, goal)})")])
    for m, goal in CONV_GOAL.items():
        r = methods.get(m)
        if r is None or not r.get("samples_per_s_fp32"):
            continue
        x = r["samples_per_s_fp32"] / res["gemm_gflops"]
        xl = r["samples_per_s_fp32"] / r["gemm_gflops_local"] if r.get("gemm_gflops_local") else None
        rows.append([f"{m} fp32 samples/s per GEMM GFLOP/s ≥ {goal} (paper budget, full size, batch 64)",
                     f"{x:.3f} ({_f(r['samples_per_s_fp32'], '{:.2f}')} samples/s / {res['gemm_gflops']:.1f} GFLOP/s; "
                     f"against the interleaved GEMMs {_f(xl, '{:.3f}')})",
                     verdict(x, goal) if full64 else "not measured here (this run is not full size, batch 64)"])
    for m, e in (res.get("decode_scaling_exponent") or {}).items():
        e4 = (res.get("decode_scaling_exponent_from_1e4") or {}).get(m)
        big = [r for r in res.get("decode_scaling", []) if r["method"] == m]
        peak = max((r["peak_rss_gib"] for r in big), default=None)
        rows.append([f"{m} decode time ∝ N^≈1.0, peak RSS < {res.get('decode_memory_gib', 2):g} GiB up to "
                     f"{max((r['points'] for r in big), default=0):,} points",
                     f"N^{_f(e, '{:.2f}')} (from 10^4: N^{_f(e4, '{:.2f}')}), peak {_f(peak, '{:.2f}')} GiB",
                     "met" if e is not None and abs(e - 1) <= 0.1 and peak is not None
                     and peak < float(res.get("decode_memory_gib", 2)) else "**not met**"])
    rows.append(["whole suite < 8 min on 2 cores", f"{res['seconds'] / 60:.1f} min", verdict(res["seconds"] / 60, 8, True)])
    return ["## Goals of the performance issue, this run", "",
            "Each value is from this file's measurements (perf.json); `of the GEMM ceiling` is the issue's metric "
            "(6 · decoder params · points · samples/s against the ceiling measured first), which over-counts the "
            "MLP decoders (see above), so the executed-FLOP fraction is given beside it.", "",
            "| goal | this run | verdict |", "|---|---|---|", *[f"| {a} | {b} | {c} |" for a, b, c in rows], ""]


OPTIMISATION_NOTES = [
    "## Optimisations (before → after)", "",
    "The before → after figures below were measured when each change was made (A/B runs of the old and the "
    "new code in one process, on the machine of that session), not by this run; they are not in perf.json. "
    "The tables above are this run's.", "",
    "1. **bf16 autocast for training** (`train.precision: bf16`, `benchmarks/fastpath.py`): matmuls in bfloat16 "
    "with fp32 accumulation, parameters / Adam state / loss in fp32; evaluation stays fp32. Measured on an "
    "Intel Xeon with AMX-BF16 (results/perf.md at commit 7e11e95, full size, batch 64, fp32 → bf16 samples/s "
    "interleaved in one run): SIS 11.2 → 27.1 (2.41×), SIS local 7.46 → 18.9 (2.53×), TDeform 5.91 → 17.1 "
    "(2.89×), LSA-small 14.8 → 22.6 (1.53×), FeaStNet 2.71 → 3.49 (1.29×); there the bf16 steps ran at 0.25 "
    "(SIS, SIS local) and 0.16 (TDeform) of the bf16 GEMM ceiling (1,239 GFLOP/s), below the issue's 0.5, and "
    "no native-bf16 machine has measured them since the later optimisations. Tolerance "
    "(tests/test_perf.py): forward output within mean 1e-2 / max 6e-2 of the output's std of fp32, and a short "
    "training run reaches a loss within 10 % of fp32's.",
    "2. **GroupedMLP keeps the activation dtype** (methods/blocks/mlp.py): the fp32 bias / skip tensors were added "
    "to bf16 activations, which promoted every hidden layer back to fp32 (GELU and its backward in fp32 plus a "
    "cast per layer). Measured on tdeform, batch 16, interleaved: fp32 7.9 s/step, bf16 before the fix 5.5 s, "
    "after 4.4 s. No change in fp32.",
    "3. Already in place before this issue (methods engineer): parts of equal shape batched into one `bmm` "
    "(GroupedMLP), the latent's share of the first and skip layers computed once per mesh, not per point.",
    "4. **Rejected: `torch.compile`** (inductor, CPU): compiling one tdeform training step took ~150 s on 2 cores "
    "and the compiled fp32 step was slower than eager (12.2 s vs 8.0 s at batch 16; bf16 compiled ≈ bf16 eager), "
    "so `train.compile` was not added.",
    "",
    "### Issue 12 (AMD EPYC, AVX2 only, 2 cores shared with other jobs: each figure is an interleaved A/B "
    "of the old and the new code in one process — CPU time with 1 thread where marked, which the load "
    "distorts least)",
    "",
    "5. **`train.precision=auto`; bf16 timed only where native** (`benchmarks/runtime.py`): on this CPU a "
    "bf16 GEMM runs 50–100× slower than fp32 (emulated; this run's ratio is at the top), so `auto` picks fp32 with the reason in timing.json, an "
    "explicit `bf16` warns once with the measured ratio, and the perf suite skips the bf16 steps (before: each "
    "bf16 step of the suite took minutes and the suite did not finish within 1,000 s on this kind of CPU).",
    "6. **GroupedMLP pads hidden widths to a multiple of 8 inside `forward`** (zero units: same function, "
    "parameters and gradients; tests/test_methods_blocks.py): an fp32 GEMM of 4·5,023 rows ran at 48 GFLOP/s "
    "at width 261 (TDeform's budget width) vs 75 at 256 and 72 at 264 (1 thread). TDeform decoder forward + "
    "backward, batch 4, 1 thread: 0.986 → 0.818 s CPU time (−17 %); SIS (W256/W80) unchanged. Whole TDeform "
    "step, batch 16, 2 threads, interleaved with the GEMM on the loaded machine: 0.543 → 0.573 samples/s "
    "(gemm_fraction_local 0.60 → 0.63; the load made the GEMM reference itself swing 10–11 GFLOP/s).",
    "7. **Biases folded into the per-mesh term, skip term as the `baddbmm` accumulator** (one full-size "
    "add less per layer input): decoder forward + backward, 1 thread: TDeform 0.987 → 0.949 s, SIS head "
    "0.450 → 0.440 s (−2…4 %).",
    "8. **FeaStNet: per-vertex FeaSt layer instead of PyG's per-edge Linear** (`methods/feastnet.py`; same "
    "parameters, equal to PyG's `FeaStConv` in float64, outputs and gradients — tests/test_methods_feastnet.py): "
    "Σ_h W_h mean_j q_ijh x_j is linear in x_j, so the Linear(C_in → 9·C_out) runs once per vertex, not once per "
    "edge (~7 edges per vertex). Layer forward + backward, batch 8, 1 thread, CPU time: 32 → 3 channels at "
    "5,023 vertices 0.92 → 0.51 s, 48 → 32 at 1,256 vertices 1.03 → 0.36 s, 64 → 48 at 314 vertices "
    "0.33 → 0.08 s. Whole step, batch 8, 2 threads (loaded): 14.9 s beside a 26.8 GFLOP/s GEMM → 8.0 s beside "
    "20.7 GFLOP/s, i.e. 0.020 → 0.048 samples/s per GEMM GFLOP/s (goal ≥ 0.03).",
    "9. **Chunked decoding** (`methods/decode.py`): the peak memory of a decode is one chunk's, so 10^6 "
    "query points per mesh fit in the 2 GiB limit (table above); before, one call materialised every layer "
    "for all points (SIS: ~4 kB of activations per point by `bytes_per_query_point`, ~4 GiB at 10^6).",
    "10. **Rejected** (measured, slower or no change here): LSA's K×K mixing with a vertex-major gather instead "
    "of `einsum` (LSA-Conv 3 → 16 channels, 1 thread: 0.160 → 0.243 s; re-measured with the whole layer "
    "vertex-major — gathers, mix, Linear — within noise of `einsum`, so not adopted); tanh-approximated GELU "
    "(slower than erf GELU on this CPU: forward 40 → 70 ms on 21M values, and it changes outputs); glibc "
    "`mallopt` from inside the process (no measurable change: `mallopt` cannot raise the mmap threshold above "
    "32 MB, and the activations that fault are larger — see 11); in-place ELU in the LSA-Conv, LSA-small and "
    "FeaSt layers (one 32 → 16 LSA-small layer, batch 16, 1 thread: 0.47 → 0.35 s CPU time, but the whole "
    "batch-64 step with the tunables of 11, alternating processes: LSA-small 4.0 / 3.9 → 4.0 / 3.5 s, FeaStNet "
    "5.8 / 5.8 → 5.2 / 6.3 s — no measurable gain, and its backward from the result changes the last digits).",
    "11. **glibc malloc tunables for the compute entry points** (`benchmarks/allocator.py`; train, evaluate, "
    "perf and method_speed re-execute themselves once, before importing torch, with `GLIBC_TUNABLES` "
    "mmap_threshold 4 GiB, trim_threshold 64 GiB, top_pad 1 GiB; `SISBENCH_ALLOCATOR=system` opts out; "
    "timing.json and perf.json record `allocator`). Found with torch.profiler + `/usr/bin/time`: glibc serves "
    "each activation above 32 MB with a fresh `mmap` and unmaps it on free, so every step page-faults its "
    "activations in again — 6.4 M minor faults in three LSA-Conv layer steps (batch 16, 1 thread), more than "
    "half their CPU time; with the tunables 0.46 M faults and the layer step 1.12 → 0.47 s. Bit-identical "
    "outputs. This suite's own measurement of the same code (batch 64, 2 threads, machine shared with a "
    "study run; glibc defaults, two runs → tunables, two runs, 10 minutes apart): LSA-small step 10.3 / 9.6 s "
    "→ 4.0 / 3.9 s once the heap has grown (the first full-size step, 9.3 s, grows it: hence a warm-up step "
    "at full size), FeaStNet 15.1 / 15.3 s → 5.8 / 5.8 s; inference batches 4.2 / 4.0 s → 1.6 / 1.6 s (LSA-small), "
    "4.6 / 5.3 s → 2.1 / 1.8 s (FeaStNet). 1 thread, batch 8, median of alternating processes: SIS step "
    "1.20 → 1.02 s CPU time (−15 %, noisier). Cost: a process keeps its peak heap until it exits.",
    "12. **MLP layers' backward multiplies by a contiguous Wᵀ** (`methods.blocks.mlp.baddbmm`, a custom "
    "autograd Function on the fp32 path; bit-identical gradients — tests/test_methods_blocks.py). Where the "
    "TDeform step's time goes (batch 8, 1 thread, CPU time per op, tunables of 11; torch.profiler's per-op "
    "times under load proved unreliable, so each op was timed alone): GEMMs ≈ 81 % (forward 92 ms, "
    "grad-weights 78 ms, grad-input 103 ms per 40,184 × 264 × 264 product), GELU forward + backward ≈ 10 % "
    "(11 + 18 ms a layer), bias copies and bias-gradient sums ≈ 4 %, the encoder, broadcast adds, loss and "
    "Adam the rest. The grad-input product is autograd's `bmm` with a transposed-view Wᵀ, which runs 12 % "
    "slower than with a contiguous one (103.1 → 91.5 ms, same bits). TDeform decoder forward + backward, "
    "alternating in one process, 1 thread, loaded machine: 1.473 → 1.449 s and 1.437 → 1.402 s (−2 %); "
    "in this suite's whole batch-64 step, 2 threads, within noise: TDeform 8.24 samples/s before and after. "
    "(Its `gemm_fraction` moved 0.69 → 0.92 between those two suite runs only because the ceiling measured "
    "first moved 136.6 → 102.6 GFLOP/s; the GEMMs interleaved with the steps spanned 90–146 GFLOP/s in one "
    "run. Compare `gemm_fraction_local` and `matmul_fraction_local`.) "
    "**Rejected**: the biases as the weight row of a constant padding unit (removes `baddbmm`'s copy of the "
    "broadcast bias and the bias-gradient sum): no gain (1.602 s vs 1.576 s for 12 alone) and other round-off.",
    "13. **Decode chunks capped at 32 MiB of activations** (`methods.decode.CHUNK_BYTES_MAX`; the memory "
    "limit still lowers them): a chunk sized only by the 2 GiB limit (134,892 points for SIS) makes every "
    "layer's output a fresh `mmap` (glibc serves blocks above 32 MiB that way) that is page-faulted in and "
    "out of cache. 2·10^5 random sphere points, one mesh, 2 threads, idle machine, alternating in one "
    "process, glibc's default allocator (as `benchmarks.export_mesh`): SIS 99,971 → 139,384 points/s "
    "(chunks 134,892 → 8,430 points, 1.40×), SIS local 56,205 → 108,193 (96,908 → 6,056 points, 1.93×); "
    "caps of 8 and 16 MiB measured alike, 64 MiB slower (113,178 / 84,487). Same outputs (chunking is "
    "exact per point; tests/test_decode.py).",
    "",
]


def write_outputs(res: dict[str, Any], out_dir: Path, stem: str = "perf",
                  render: Callable[[dict[str, Any]], str] | None = None) -> Path:
    """``<stem>.json`` and ``<stem>.md`` (``render``, default this suite's tables) in ``out_dir``, atomically."""
    out_dir.mkdir(parents=True, exist_ok=True)
    jpath = out_dir / f"{stem}.json"
    save_json(jpath, res)
    with atomic_path(out_dir / f"{stem}.md") as tmp:
        tmp.write_text((render or render_markdown)(res))
    return jpath


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.perf", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(REPO / "results"), help="output folder (perf.json, perf.md)")
    ap.add_argument("--dataset", default="synth_face")
    ap.add_argument("--size", default="full", choices=("tiny", "small", "full"))
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--train-steps", type=int, default=3, help="timed training steps per precision (MLP methods)")
    ap.add_argument("--conv-train-steps", type=int, default=3,
                    help="timed training steps (mesh-convolution methods)")
    ap.add_argument("--infer-batches", type=int, default=2)
    ap.add_argument("--methods", type=lambda s: s.split(","), default=list(METHODS))
    ap.add_argument("--precisions", type=lambda s: s.split(","), default=["fp32", "bf16"])
    ap.add_argument("--mlp-only-bf16", action="store_true", help="measure the mesh-convolution methods in fp32 only")
    ap.add_argument("--budget-scale", type=float, default=None, help="params.budget_scale (default: paper budget)")
    ap.add_argument("--frames", type=int, default=96, help="generator meshes used for stats and batches")
    ap.add_argument("--sphere-sizes", type=lambda s: [int(x) for x in s.split(",")], default=[1000, 5000, 20000, 50000])
    ap.add_argument("--queries", type=int, default=100_000)
    ap.add_argument("--loader-meshes", type=int, default=None, help="default: the full training split's size")
    ap.add_argument("--loader-batches", type=int, default=None, help="default: one whole epoch")
    ap.add_argument("--no-deviation", dest="deviation", action="store_false")
    ap.add_argument("--machine-note", default=None, help="a note on the machine for perf.md (e.g. 'shared with other jobs')")
    ap.add_argument("--force-bf16", action="store_true",
                    help="time bf16 training steps even where the CPU has no native bf16 (slow: minutes per step)")
    ap.add_argument("--decode-methods", type=lambda s: [x for x in s.split(",") if x], default=["sis", "sis_local"],
                    help="methods of the decode-scaling table (empty: skip it)")
    ap.add_argument("--decode-points", type=lambda s: [int(x) for x in s.split(",")], default=list(DECODE_POINTS))
    ap.add_argument("--decode-memory-gib", type=float, default=2.0)
    ap.add_argument("--loader-child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--decode-child", default=None, help=argparse.SUPPRESS)
    return ap.parse_args(argv)


@report_user_errors
def main(argv=None) -> None:
    args = parse_args(argv)
    if args.loader_child:
        print(json.dumps(loader_child(args.loader_child, args.batch, args.loader_batches)))
        return
    if args.decode_child:
        print(json.dumps(decode_child(args.decode_child.split(","), args.decode_points, args.dataset, args.size,
                                      args.decode_memory_gib)))
        return
    unknown = [m for m in args.methods if not (CONF / "method" / f"{m}.yaml").is_file()]
    if unknown:
        raise UserError(f"--methods: unknown method(s) {', '.join(unknown)} (no conf/method/<name>.yaml)")
    from benchmarks.runtime import ensure_writable_dir

    out = ensure_writable_dir(Path(args.out), "--out folder")   # before a 10-minute run, not after
    res = run_suite(args)
    path = write_outputs(res, out)
    log(f"wrote {path} and {out / 'perf.md'} ({res['seconds'] / 60:.1f} min)")
    print(path)


if __name__ == "__main__":
    main()
