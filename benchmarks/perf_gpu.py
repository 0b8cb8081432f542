"""Accelerator performance (issue 13): the paper profile's cost and Table I's time column on a GPU.

    python -m benchmarks.perf_gpu                       # CUDA; → results/perf_gpu.{json,md}
    python -m benchmarks.perf_gpu --device cpu --size tiny --steps 1 --out /tmp/x   # dry run on a CPU

For each dataset at paper size (``profile=paper``: full data, batch 64, the full Table I decoder
budgets) and each learned method (SIS, SIS local, SIS w/o fusion, LSA-small, FeaStNet, TDeform):

* **training step** (forward + backward + Adam) in fp32 and in bf16 autocast (bf16 only where the
  device computes it natively, ``benchmarks.runtime.bf16_native``), the precisions interleaved step by
  step, every interval ended by a device synchronisation (``benchmarks.perf.measure_method``, the CPU
  suite's code with ``device=``), after warm-up steps on a small and on a full batch; median of
  ``--steps``;
* **per-epoch time** = ⌈n_train / batch⌉ × median step + one validation pass (the test-set pass scaled
  to the validation split's size), with n_train / n_val the prepared dataset's split sizes
  (``data_pipelines.splits.make_splits``, as ``prepare`` computes them) → the paper profile's
  **projected training time** = epochs × per-epoch time (a projection from timed steps: no 200-epoch run);
* **test-set inference** (Table I's time column): SPEC §6's protocol, ``benchmarks.timing.time_inference``
  — the whole test split in batches of ``eval.batch_size`` already on the device, fp32, no_grad,
  warm-up, CUDA-synchronised, median of ``--infer-repeats`` full passes — beside the paper's
  RTX 2080 Ti + AMD 3700X times (``benchmarks.paper``). BCI (no training) gets its inference time only.

The batches hold procedural meshes of the generator (timing does not depend on the coordinates);
the template, sphere map and hierarchy are the real ones of the dataset at that size. Each method
is measured inside its own ``try``: an error (a CUDA kernel without a deterministic implementation,
say) is recorded in the JSON and the table, and the run goes on; the JSON and Markdown are rewritten
(atomically) after every method, so a run stopped at its time limit keeps what it measured.
``--device cpu`` runs all of it on a CPU — tests/test_perf_gpu.py does, on tiny sizes — so GPU
minutes go to measuring, not debugging.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from benchmarks import perf
from benchmarks.paper import HARDWARE as PAPER_HARDWARE, METHOD_LABELS, paper_dataset, paper_row
from data_pipelines.errors import UserError, report_user_errors

REPO = perf.REPO
LEARNED = ("sis", "sis_local", "sis_wo_fusion", "lsa_small", "feastnet", "tdeform")
METHODS = LEARNED + ("bci",)
DATASETS = ("synth_face", "synth_body")


def log(msg: str) -> None:
    print(f"[perf_gpu {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def device_info(device: torch.device) -> dict[str, Any]:
    """Device name, driver, torch / CUDA / cuDNN versions (the accelerator's, or the CPU model)."""
    from benchmarks.runtime import cpu_model, environment_info

    info = environment_info(device)
    info.update({"python": platform.python_version(), "cpu_model": cpu_model()})
    if device.type == "cuda":
        props = torch.cuda.get_device_properties(device)
        info.update({"device_name": props.name, "memory_gib": round(props.total_memory / 2**30, 1),
                     "multiprocessors": props.multi_processor_count, "capability": f"{props.major}.{props.minor}",
                     "cudnn": torch.backends.cudnn.version(), "tf32_matmul": torch.backends.cuda.matmul.allow_tf32,
                     "driver": nvidia_driver()})
    else:
        info["device_name"] = info["cpu_model"]
    return info


def nvidia_driver() -> str | None:
    exe = shutil.which("nvidia-smi")
    if not exe:
        return None
    try:
        r = subprocess.run([exe, "--query-gpu=driver_version", "--format=csv,noheader"], capture_output=True,
                           text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return r.stdout.strip().splitlines()[0] if r.returncode == 0 and r.stdout.strip() else None


def split_sizes(dataset: str, size: str) -> dict[str, int]:
    """Train / val / test sizes of the prepared dataset (what ``prepare`` computes; no files written)."""
    from data_pipelines.sources import open_source
    from data_pipelines.splits import make_splits, subsample_splits

    ds = perf.compose([f"dataset={dataset}", f"dataset.size={size}"]).dataset
    source = open_source(ds)
    sp = make_splits(source, ds)
    if str(ds.source) != "synthetic":
        sp, _ = subsample_splits(sp, size)
    return {k: int(len(v)) for k, v in sp.items()}


def test_set_batches(data, cfg, device: torch.device, n_test: int, seed: int = 0) -> list[dict]:
    """The test split's batches (eval.batch_size, the last one partial) of generator meshes, on the device;
    SR methods get their inputs at ``task.points`` (drawn here, outside the timed passes)."""
    from benchmarks.batches import BatchMaker, actual_points

    bm = BatchMaker(data, cfg, device)
    n_pts = actual_points(int(cfg.task.points), data) if bm.sr else None
    X = np.asarray(data.splits["train"])
    rng = np.random.default_rng(seed)
    B = int(cfg.eval.batch_size)
    out = []
    for k, start in enumerate(range(0, n_test, B)):
        n = min(B, n_test - start)
        idx = rng.choice(len(X), size=n, replace=n > len(X))
        out.append(bm.make(X[idx], np.random.default_rng([seed, k]) if bm.sr else None, n_pts))
    return out


def build_method(cfg, data, device: torch.device) -> torch.nn.Module:
    """The method's model on the device, seeded (one per method: its training steps, then its timed
    test-set passes; the time of a pass does not depend on the weights)."""
    from benchmarks.evaluate import build_model

    torch.manual_seed(0)
    model, _ = build_model(cfg, data)
    return model.to(device)


def measure_inference(method: str, model: torch.nn.Module, data, cfg, device: torch.device, n_test: int,
                      repeats: int, warmup: int) -> dict[str, Any]:
    from benchmarks.timing import time_inference

    model = model.eval()
    batches = test_set_batches(data, cfg, device, n_test)
    t = time_inference(lambda b: model(b), batches, device, repeats=repeats, warmup=warmup)
    return {"test_set_inference_s": t["median_s"], "inference_repeats_s": t["repeats_s"],
            "inference_batches": t["batches"], "eval_batch_size": int(cfg.eval.batch_size)}


def dataset_setup(dataset: str, size: str, frames: int) -> tuple[Any, dict[str, int], float]:
    """(RunData, split sizes, seconds): the template with its sphere map and hierarchy (CPU work)."""
    t0 = time.perf_counter()
    data, _, _ = perf.template_data(dataset, size, n_frames=frames)
    return data, split_sizes(dataset, size), time.perf_counter() - t0


def start_setups(args) -> dict[str, Any]:
    """Every dataset's setup at once, in spawned processes: half a minute or more of sphere maps and
    decimation per full-size template on the host CPU, while the GPU would idle (spawned, not forked:
    no CUDA state is inherited)."""
    import concurrent.futures as cf
    import multiprocessing as mp

    if len(args.datasets) < 2:
        return {}
    pool = cf.ProcessPoolExecutor(len(args.datasets), mp_context=mp.get_context("spawn"))
    futures = {d: pool.submit(dataset_setup, d, args.size, args.frames) for d in args.datasets}
    pool.shutdown(wait=False)
    return futures


def measure_dataset(dataset: str, args, device: torch.device, res: dict, write, setup=None) -> None:
    from benchmarks.runtime import set_determinism

    data, sizes, setup_s = setup.result() if setup is not None else dataset_setup(dataset, args.size, args.frames)
    entry: dict[str, Any] = {"vertices": int(data.n_vertices), "splits": sizes, "methods": {}, "setup_s": setup_s}
    res["datasets"][dataset] = entry
    log(f"{dataset}-{args.size}: splits {sizes} (setup {entry['setup_s']:.0f} s)")
    for m in args.methods:
        t1 = time.perf_counter()
        r: dict[str, Any] = {}
        entry["methods"][m] = r
        try:
            cfg = perf.method_cfg(m, dataset, args.size, args.budget_scale)
            r["deterministic"] = bool(cfg.train.get("deterministic", True))
            set_determinism(r["deterministic"], None)                           # what a user's run gets
            model = build_method(cfg, data, device)
            if m in LEARNED:
                B = int(args.batch or cfg.train.batch_size)
                s = perf.measure_method(m, data, cfg, batch_size=B, train_steps=args.steps, infer_batches=1,
                                        precisions=res["precisions"], gemm_ref=res["gemm_gflops"],
                                        gemm_ref_bf16=res.get("gemm_gflops_bf16"), local_gemm=False,
                                        warmup_batch=min(8, B), device=device, model=model)
                keep = ("decoder_params", "total_params", "points", "batch_size", "step_s", "matmul_gflop_per_sample",
                        "precision", "gemm_fraction", "gemm_fraction_of_dtype_ceiling", "task")
                r.update({k: s[k] for k in keep if k in s})
                for p in res["precisions"]:
                    r[f"samples_per_s_{p}"] = s[f"samples_per_s_{p}"]
                    r[f"matmul_fraction_{p}"] = s.get(f"matmul_fraction_{p}")
            r.update(measure_inference(m, model, data, cfg, device, sizes["test"], args.infer_repeats,
                                       args.infer_warmup))
            if m in LEARNED:
                epochs = int(cfg.train.epochs)
                steps = math.ceil(sizes["train"] / r["batch_size"])
                val_s = r["test_set_inference_s"] * sizes["val"] / max(sizes["test"], 1)
                r["epochs"], r["steps_per_epoch"], r["val_pass_s"] = epochs, steps, val_s
                for p in res["precisions"]:
                    step = float(np.median(r["step_s"][p]))
                    r[f"epoch_s_{p}"] = steps * step + val_s
                    r[f"paper_profile_train_h_{p}"] = epochs * r[f"epoch_s_{p}"] / 3600
            if device.type == "cuda":
                r["peak_memory_gib"] = torch.cuda.max_memory_allocated(device) / 2**30
                torch.cuda.reset_peak_memory_stats(device)
        except Exception as exc:   # recorded, the run goes on (one prepared script, one rerun)
            r["error"] = f"{type(exc).__name__}: {exc}"[:500]
            log(f"{dataset} {m}: ERROR {r['error']}")
        r["seconds"] = time.perf_counter() - t1
        if "error" not in r:
            sps = ", ".join(f"{p} {r[f'samples_per_s_{p}']:.1f}/s" for p in res["precisions"] if f"samples_per_s_{p}" in r)
            log(f"{dataset} {m}: {sps or 'no training'}; test set {r['test_set_inference_s']:.3f} s ({r['seconds']:.0f} s)")
        write(res)


def run(args) -> dict[str, Any]:
    from benchmarks.runtime import bf16_native, ensure_writable_dir, select_device

    t_start = time.perf_counter()
    if args.require_cuda and not torch.cuda.is_available():
        raise UserError(f"--device {args.device}: no CUDA device here (a dry run on a CPU: --device cpu)")
    # what a training run (train.deterministic: true, the default) gives cuBLAS, set before its first call
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    device = select_device(args.device)
    ensure_writable_dir(Path(args.out), "--out folder")       # before minutes of measuring, not after
    setups = start_setups(args)
    native, why = bf16_native(device)
    precisions = [p for p in args.precisions if p == "fp32" or native or args.force_bf16]
    res: dict[str, Any] = {"environment": device_info(device), "precisions": precisions,
                           "bf16_native": native, "bf16_native_reason": why,
                           "settings": {"size": args.size, "batch_size": args.batch, "steps": args.steps,
                                        "infer_repeats": args.infer_repeats, "infer_warmup": args.infer_warmup,
                                        "methods": list(args.methods), "datasets": list(args.datasets),
                                        "budget_scale": args.budget_scale, "profile": "paper"},
                           "paper_hardware": PAPER_HARDWARE, "datasets": {}}
    if "bf16" in args.precisions and "bf16" not in precisions:
        res["bf16_skipped"] = f"{why}: bf16 not timed"
    rows = 64 * 5023
    res["gemm_shape"] = [rows, 256, 256]
    res["gemm_gflops"] = perf.gemm_gflops(rows, repeats=args.gemm_repeats, device=device)
    if "bf16" in precisions:
        res["gemm_gflops_bf16"] = perf.gemm_gflops(rows, dtype=torch.bfloat16, repeats=args.gemm_repeats, device=device)
    log(f"{res['environment']['device_name']}: GEMM fp32 {res['gemm_gflops']:.0f} GFLOP/s"
        + (f", bf16 {res['gemm_gflops_bf16']:.0f}" if "gemm_gflops_bf16" in res else "") + f"; precisions {precisions}")
    out = Path(args.out)

    def write(r: dict) -> None:
        r["seconds"] = time.perf_counter() - t_start
        write_outputs(r, out)

    for ds in args.datasets:
        measure_dataset(ds, args, device, res, write, setups.get(ds))
    write(res)
    return res


# ------------------------------------------------------------------------------------ outputs


def _f(x, fmt="{:.3g}") -> str:
    return "–" if x is None else fmt.format(x)


def render_markdown(res: dict[str, Any]) -> str:
    env = res["environment"]
    precs = res["precisions"]
    lines = ["# Performance on an accelerator (benchmarks.perf_gpu)", "",
             f"`python -m benchmarks.perf_gpu` on **{env.get('device_name')}** (device `{env.get('device')}`"
             + (f", driver {env['driver']}" if env.get("driver") else "")
             + f"; torch {env.get('torch')}" + (f", CUDA {env['cuda']}" if env.get("cuda") else "")
             + (f", cuDNN {env['cudnn']}" if env.get("cudnn") else "")
             + f"; host CPU {env.get('cpu_model')}, {env.get('cpu_count')} cores). Whole run: {res.get('seconds', 0) / 60:.1f} min.",
             "",
             f"Profile `paper` (SPEC §5): data size `{res['settings']['size']}`, full Table I budgets"
             + (f" × {res['settings']['budget_scale']}" if res["settings"].get("budget_scale") else "")
             + f", batch {res['settings']['batch_size']}; training steps timed in {', '.join(precs)} "
             f"({res['settings']['steps']} interleaved step(s) each after warm-up, median), every interval device-synchronised. "
             f"GEMM ({res['gemm_shape'][0]} × {res['gemm_shape'][1]}) @ ({res['gemm_shape'][1]} × {res['gemm_shape'][2]}): fp32 **{res['gemm_gflops']:.0f} GFLOP/s**"
             + (f", bf16 **{res['gemm_gflops_bf16']:.0f} GFLOP/s**" if res.get("gemm_gflops_bf16") else "") + "."]
    if res.get("bf16_skipped"):
        lines += ["", f"bf16 skipped: {res['bf16_skipped']}."]
    lines += ["", "Per-epoch time = ⌈n_train / batch⌉ × median step + one validation pass; projected training = "
              "the paper profile's epochs × per-epoch time (from timed steps, not a 200-epoch run). Test-set inference: "
              "SPEC §6 (whole test split on the device, fp32, no_grad, warm-up, median of full passes, synchronised); "
              f"the paper's times were measured on an {res['paper_hardware']} on the real COMA / DFAUST test sets.", ""]
    for ds, entry in res["datasets"].items():
        sp = entry["splits"]
        lines += [f"## {ds} ({entry['vertices']:,} vertices; train {sp['train']:,} / val {sp['val']:,} / test {sp['test']:,} meshes"
                  f"; paper dataset: {paper_dataset(ds) or '–'})", ""]
        head = ["method", "decoder params"] + [f"samples/s {p}" for p in precs]
        if "bf16" in precs:
            head.append("bf16 speed-up")
        head += [f"epoch s {p}" for p in precs] + [f"paper profile h {p}" for p in precs]
        head += ["test-set inference s", "paper's time s (2080 Ti)", "peak GPU GiB"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * 1 + "---:|" * (len(head) - 1)]
        for m, r in entry["methods"].items():
            label = METHOD_LABELS.get(m, m)
            if "error" in r:
                lines.append(f"| {label} | error: {r['error'].replace('|', '/')} |" + " |" * (len(head) - 2))
                continue
            pr = paper_row(ds, m)
            cells = [label, _f(r.get("decoder_params"), "{:,}")]
            cells += [_f(r.get(f"samples_per_s_{p}"), "{:.1f}") for p in precs]
            if "bf16" in precs:
                a, b = r.get("samples_per_s_fp32"), r.get("samples_per_s_bf16")
                cells.append(_f(b / a if a and b else None, "{:.2f}×"))
            cells += [_f(r.get(f"epoch_s_{p}"), "{:.1f}") for p in precs]
            cells += [_f(r.get(f"paper_profile_train_h_{p}"), "{:.2f}") for p in precs]
            cells += [_f(r.get("test_set_inference_s"), "{:.3f}"), _f(pr.time_s if pr else None, "{:.3f}"),
                      _f(r.get("peak_memory_gib"), "{:.2f}")]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_outputs(res: dict[str, Any], out_dir: Path) -> Path:
    return perf.write_outputs(res, out_dir, "perf_gpu", render_markdown)


def parse_args(argv: Sequence[str] | None = None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.perf_gpu", description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cuda", help="cuda (default) | cpu (a dry run) | auto")
    ap.add_argument("--out", default=str(REPO / "results"), help="output folder (perf_gpu.json, perf_gpu.md)")
    ap.add_argument("--datasets", type=lambda s: s.split(","), default=list(DATASETS))
    ap.add_argument("--size", default="full", choices=("tiny", "small", "full"))
    ap.add_argument("--methods", type=lambda s: s.split(","), default=list(METHODS))
    ap.add_argument("--precisions", type=lambda s: s.split(","), default=["fp32", "bf16"])
    ap.add_argument("--force-bf16", action="store_true", help="time bf16 even where the device has no native bf16")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--steps", type=int, default=10, help="timed training steps per precision")
    ap.add_argument("--infer-repeats", type=int, default=5)
    ap.add_argument("--infer-warmup", type=int, default=2)
    ap.add_argument("--gemm-repeats", type=int, default=20)
    ap.add_argument("--frames", type=int, default=96, help="generator meshes used for stats and batches")
    ap.add_argument("--budget-scale", type=float, default=None, help="params.budget_scale (default: paper budget)")
    args = ap.parse_args(argv)
    args.require_cuda = args.device == "cuda"
    unknown = [m for m in args.methods if m not in METHODS]
    if unknown:
        raise UserError(f"--methods: unknown method(s) {', '.join(unknown)} (use {', '.join(METHODS)})")
    bad = [d for d in args.datasets if not (perf.CONF / "dataset" / f"{d}.yaml").is_file()]
    if bad:
        raise UserError(f"--datasets: unknown dataset(s) {', '.join(bad)} (no conf/dataset/<name>.yaml)")
    if args.steps < 1 or args.infer_repeats < 3:
        raise UserError("--steps must be ≥ 1 and --infer-repeats ≥ 3 (SPEC §6)")
    for p in args.precisions:
        if p not in ("fp32", "bf16"):
            raise UserError(f"--precisions: unknown precision {p!r} (fp32, bf16)")
    return args


@report_user_errors
def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    res = run(args)
    log(f"wrote {Path(args.out) / 'perf_gpu.json'} and perf_gpu.md ({res['seconds'] / 60:.1f} min)")


if __name__ == "__main__":
    main()
