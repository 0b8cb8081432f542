"""Forward+backward time of every method on a full-size batch (SPEC §4, speed).

    python -m benchmarks.method_speed [--batch 64] [--repeats 3] [--methods sis lsa_small ...]
                                      [--threads N] [--budget 378000]

Template: the procedural COMA-like face at full size (5,023 vertices, 3 parts: data_pipelines'
generator + hierarchy), sphere points = each part's normalised centred positions (timing does not
depend on the map), decoders at the paper's face budget. Super-resolution methods get a 1,000-point
subset per batch. Prints the median of ``--repeats`` timed passes after one warm-up, per method;
no thresholds (informational).
"""
from __future__ import annotations

if __name__ == "__main__":   # before torch: glibc reads malloc tunables only at start (benchmarks/allocator.py)
    from benchmarks.allocator import reexec_tuned

    reexec_tuned()

import argparse
import statistics
import sys
import time

import numpy as np
import torch

METHODS = ("sis", "sis_local", "sis_wo_fusion", "lsa_small", "feastnet", "tdeform", "bci")


def full_face_context():
    from data_pipelines.hierarchy import build_hierarchy
    from data_pipelines.synthetic import generate
    from data_pipelines.topology import split_parts
    from methods.context import TemplateContext

    ds = generate("synth_face", "full", 0)
    V, F = np.asarray(ds.template_V), np.asarray(ds.F)
    parts = split_parts(V, F, ds.labels)
    part = np.zeros(len(V), dtype=np.int64)
    S = np.zeros_like(V)
    for i, p in enumerate(parts):
        ids = np.asarray(p.vertices)
        part[ids] = i
        c = V[ids] - V[ids].mean(0)
        S[ids] = c / np.linalg.norm(c, axis=1, keepdims=True)
    h = build_hierarchy(V, F)
    rng = np.random.default_rng(0)
    X = np.stack([V + rng.normal(0, 1e-3, V.shape) for _ in range(16)])
    return TemplateContext.from_arrays(V, F, part, S, h.vertices, h.down, h.up, h.neighbours,
                                       mean=X.mean(0), std=X.std(0), level_faces=h.faces,
                                       name="synth_face")


def make_batch(ctx, B: int, sr: bool):
    from data_pipelines.sampling import SuperResolutionSampler

    from benchmarks.batches import Batch

    x = torch.randn(B, ctx.n_vertices, 3)
    batch = Batch()
    batch.target = x
    if sr:       # as the harness's batches: the sparse input only, the full mesh withheld
        s = SuperResolutionSampler(ctx.part.numpy(), ctx.sphere.numpy()).sample(
            1000, B, np.random.default_rng(0)).to_torch()
        batch.update(sr=s, points_xyz=x[torch.arange(B)[:, None], s.sample_ids])
    else:
        batch["x"] = x
    return batch


def time_method(model, batch, repeats: int) -> tuple[float, float]:
    trainable = any(p.requires_grad for p in model.parameters())
    fwd, both = [], []
    for i in range(repeats + 1):
        t0 = time.perf_counter()
        y = model(batch)
        t1 = time.perf_counter()
        if trainable:
            (y - batch.target).abs().mean().backward()
            model.zero_grad(set_to_none=True)
        t2 = time.perf_counter()
        if i:                       # first pass = warm-up
            fwd.append(t1 - t0)
            both.append(t2 - t0)
        del y
    return statistics.median(both), statistics.median(fwd)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--budget", type=int, default=None, help="decoder budget (default: paper, 378K)")
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    a = ap.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    from hydra import compose, initialize_config_dir
    from pathlib import Path

    from methods import build_method

    ctx = full_face_context()
    conf = Path(__file__).resolve().parents[1] / "conf"
    print(f"template V={ctx.n_vertices} parts={ctx.part_sizes} levels={ctx.level_sizes}; batch "
          f"{a.batch}; torch {torch.__version__}, {torch.get_num_threads()} threads", file=sys.stderr)
    print(f"{'method':<15}{'decoder':>10}{'fwd+bwd s':>11}{'fwd s':>9}")
    for name in a.methods:
        ov = [f"method={name}", "profile=paper", "dataset=synth_face"]
        if a.budget:
            ov.append(f"params.budget={a.budget}")
        with initialize_config_dir(config_dir=str(conf), version_base=None):
            cfg = compose("config", overrides=ov)
        torch.manual_seed(0)
        model = build_method(cfg.method, ctx)
        batch = make_batch(ctx, a.batch, name in ("sis_local", "sis_wo_fusion", "bci"))
        both, fwd = time_method(model, batch, a.repeats)
        print(f"{name:<15}{model.decoder_parameters():>10,}{both:>11.3f}{fwd:>9.3f}", flush=True)


if __name__ == "__main__":
    main()
