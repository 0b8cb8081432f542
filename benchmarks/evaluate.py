"""Evaluation (SPEC §6): L2 mm, super-resolution by input size, dense error, inference time.

``python -m benchmarks.evaluate <same overrides as train> hydra.run.dir=<run dir>`` re-scores the
run's checkpoint (``eval.checkpoint``: best | last) and rewrites ``metrics.json`` / ``timing.json``.
``evaluate_model`` is also what ``benchmarks.train`` calls at the end of training.
"""
from __future__ import annotations

if __name__ == "__main__":   # before torch: glibc reads malloc tunables only at start (benchmarks/allocator.py)
    from benchmarks.allocator import reexec_tuned

    reexec_tuned()

import logging
import sys
import time
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from omegaconf import DictConfig
from tqdm import tqdm

from benchmarks import metrics as M
from benchmarks.batches import BatchMaker, actual_points, is_sr, paired_inputs
from benchmarks.fastpath import check_prediction
from benchmarks.rundata import RunData, build_context, load_run_data
from benchmarks.runtime import (
    config_diff,
    config_for_fingerprint,
    ensure_writable_dir,
    environment_info,
    fingerprint,
    load_checkpoint,
    seed_everything,
    select_device,
    set_determinism,
)
from benchmarks.timing import time_inference
from benchmarks.settings import check_setting, check_settings
from data_pipelines.cli import check_overrides
from data_pipelines.errors import UserError, report_user_errors
from data_pipelines.mesh_io import read_json, save_json

log = logging.getLogger("benchmarks")

# ------------------------------------------------------------------------------- shared helpers


def out_dir(cfg: DictConfig) -> Path:
    """cfg.out_dir, else Hydra's run/sweep job dir, else the cwd."""
    if cfg.get("out_dir"):
        return Path(str(cfg.out_dir))
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except Exception:
        return Path.cwd()


def attach_log_file(path: Path) -> None:
    """Log to ``path`` unless a handler already writes there (Hydra's job log does under the CLI)."""
    root = logging.getLogger()
    path = path.resolve()
    for h in root.handlers:
        if isinstance(h, logging.FileHandler) and Path(h.baseFilename).parent == path.parent:
            return
    for h in log.handlers:
        if isinstance(h, logging.FileHandler):
            log.removeHandler(h)
            h.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    fh = logging.FileHandler(path)
    fh.setFormatter(logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"))
    log.addHandler(fh)
    log.setLevel(logging.INFO)


def progress_enabled(cfg: DictConfig) -> bool:
    p = cfg.train.get("progress", "auto")
    if isinstance(p, bool):
        return p
    return str(p) == "true" or (str(p) == "auto" and sys.stderr.isatty())


def method_name(cfg: DictConfig) -> str:
    name = cfg.method.get("name") if "method" in cfg else None
    if name:
        return str(name)
    try:
        from hydra.core.hydra_config import HydraConfig

        return str(HydraConfig.get().runtime.choices["method"])
    except Exception:
        target = cfg.method.get("_target_") if "method" in cfg else None
    return str(target or "unknown").rsplit(".", 1)[-1]


def build_model(cfg: DictConfig, data: RunData, build_method=None):
    """(model, context): cfg.method instantiated with the template context (``build_method(cfg, data)`` in tests)."""
    from methods.base import check_task

    if build_method is not None:
        model, ctx = build_method(cfg, data), None
    else:
        from methods import build_method as instantiate_method

        ctx = build_context(data, cfg)
        model = instantiate_method(cfg.method, ctx, (cfg.get("params") or {}).get("min_channels"))
    check_task(model, str(cfg.task.name))
    return model, ctx


def is_trainable(model: torch.nn.Module) -> bool:
    return bool(getattr(model, "trainable", True)) and any(p.requires_grad for p in model.parameters())


def param_counts(model: torch.nn.Module) -> dict[str, int]:
    total = int(model.total_parameters()) if hasattr(model, "total_parameters") else sum(p.numel() for p in model.parameters())
    dec = int(model.decoder_parameters()) if hasattr(model, "decoder_parameters") else total
    return {"decoder_params": dec, "total_params": total}


def check_fingerprint(ck: dict, cfg: DictConfig, path: Path) -> None:
    if ck.get("fingerprint") != fingerprint(cfg):
        diff = config_diff(ck.get("config", {}), config_for_fingerprint(cfg))
        raise UserError(
            f"{path}: checkpoint was written by a different config ({'; '.join(diff[:8]) or 'unknown difference'}); "
            "use another hydra.run.dir (or out_dir) or delete that folder"
        )


# identity keys that runs written before them lack: absent from a run's record means "not recorded", not "other data"
LATER_IDENTITY_KEYS = ("hierarchy",)


def data_identity(data: RunData) -> dict[str, str]:
    """What a run was trained on: the prepared files' sha256 (manifest, verified against the files
    when loaded), the sphere map's and the hierarchy's (``hierarchy_sha256``)."""
    import hashlib

    from data_pipelines.hierarchy import Hierarchy, hierarchy_sha256

    ident = {name: str(sha) for name, sha in sorted((data.manifest.get("files") or {}).items())}
    ident["sphere"] = hashlib.sha256(np.ascontiguousarray(data.sphere, dtype=np.float64).tobytes()).hexdigest()
    if isinstance(data.hierarchy, Hierarchy):
        ident["hierarchy"] = hierarchy_sha256(data.hierarchy)
    return ident


def check_run_data(out: Path, data: RunData) -> None:
    """Refuse a run folder whose run was trained on other data (same config, other ``paths.data``
    or a rebuilt dataset): resuming or re-scoring it would mix two datasets."""
    import json

    run_json = Path(out) / "run.json"
    if not run_json.is_file():
        return
    try:
        prev = json.loads(run_json.read_text()).get("data")
    except Exception:
        raise UserError(f"{run_json}: unreadable; remove the folder or choose another hydra.run.dir") from None
    if not prev:
        return
    now = data_identity(data)
    differ = sorted(k for k in set(prev) | set(now) if prev.get(k) != now.get(k)
                    and not (k in LATER_IDENTITY_KEYS and k not in prev))
    if differ:
        raise UserError(f"{out}: holds a run trained on other data ({', '.join(differ)} differ from "
                        f"{data.manifest.get('folder') or 'the prepared dataset'}); choose another "
                        "hydra.run.dir (or out_dir) or delete that folder")


def test_split_id(data: RunData) -> str:
    """What the test meshes are: the prepared test split's sha256 (manifest), so that comparisons
    can refuse runs scored on different test sets."""
    return str((data.manifest.get("files") or {}).get("test.npy", ""))


def labels(cfg: DictConfig, data: RunData) -> dict[str, Any]:
    return {
        "dataset": str(cfg.dataset.name),
        "size": str(cfg.dataset.get("size", "")),
        "method": method_name(cfg),
        "task": str(cfg.task.name),
        "profile": str(cfg.get("profile_name", "custom")),
        "variant": str(cfg.get("variant_name", "paper")),
        "sphere_map": str(cfg.get("sphere_map", "auto") or "auto"),
        "data": "procedural" if data.synthetic else "real",
        "seed": int(cfg.seed),
        **budget_labels(cfg),
    }


def budget_labels(cfg: DictConfig) -> dict[str, Any]:
    """The parameter budget every method of this run is held to (``params``; methods.budget):
    ``budget_target`` (None where the dataset's family has no paper budget) and what it counts."""
    from methods.budget import resolve_target

    p = cfg.get("params") or {}
    target = resolve_target(str(cfg.dataset.get("kind") or ""), p.get("budget"), float(p.get("budget_scale", 1.0) or 1.0))
    return {"budget_target": target, "budget_count": str(p.get("count", "decoder"))}


# ------------------------------------------------------------------------------- evaluation


def _chunks(n: int, size: int):
    return [np.arange(i, min(i + size, n)) for i in range(0, n, size)]


def predict(model, bm: BatchMaker, X, cfg: DictConfig, n_points: int | None, desc: str, progress: bool,
            split: str = "test", repeat: int = 0, n_nominal: int | None = None, cache: dict | None = None):
    """Metre predictions on split array ``X`` plus the model-space batches (kept for timing).

    Super-resolution: mesh i of ``split`` gets its own input subset, drawn by
    ``batches.sr_input_rng(seed, split, i, repeat, n_nominal)`` (paired across methods). ``cache``
    (a dict) keeps the drawn inputs between calls (validation every epoch).
    """
    batches, preds = [], []
    with torch.no_grad():
        for bi, idx in enumerate(tqdm(_chunks(len(X), int(cfg.eval.batch_size)), desc=desc, disable=not progress, file=sys.stderr, leave=False)):
            inputs = None
            if bm.sr:
                key = (split, repeat, n_nominal, bi)
                inputs = cache.get(key) if cache is not None else None
                if inputs is None:
                    inputs = paired_inputs(bm, int(cfg.seed), split, idx, repeat, int(n_nominal), int(n_points))
                    if cache is not None:
                        cache[key] = inputs
            b = bm.make(np.asarray(X[idx]), None, n_points, inputs=inputs)
            batches.append(b)
            y = model(b)
            check_prediction(model, y, (len(idx), bm.data.n_vertices, 3), "forward(batch)")
            check_finite(model, y, split, idx)
            preds.append(bm.to_metres(y).double().cpu().numpy())
    return np.concatenate(preds), batches


def check_finite(model, y: torch.Tensor, split: str, rows: np.ndarray) -> None:
    """A prediction with NaN or Inf would make every error of the run NaN: refuse it, naming the mesh."""
    ok = torch.isfinite(y).flatten(1).all(dim=1)
    if not bool(ok.all()):
        bad = int(np.asarray(rows)[int((~ok).nonzero()[0, 0])])
        name = getattr(model, "method_name", type(model).__name__)
        raise UserError(f"method {name}: its prediction of {split} mesh {bad} contains NaN or Inf "
                        f"({int((~ok).sum())} of {len(ok)} meshes in that batch); no metrics were written")


def score(model, bm: BatchMaker, X, cfg: DictConfig, n_nominal: int | None, desc: str, progress=False,
          split: str = "test", repeat: int = 0, cache: dict | None = None):
    """(per-mesh L2 mm, batches, metre predictions) for one draw (``repeat``) of the inputs."""
    n = actual_points(n_nominal, bm.data) if n_nominal else None
    pred, batches = predict(model, bm, X, cfg, n, desc, progress, split, repeat, n_nominal, cache)
    return M.l2_mm_per_mesh(pred, np.asarray(X, dtype=np.float64)), batches, pred


def sr_repeats(cfg: DictConfig) -> int:
    r = int(cfg.eval.get("sr_repeats", 1) or 1)
    if r < 1:
        raise UserError(f"eval: field 'sr_repeats' must be ≥ 1, got {r}")
    return r


def dense_error(model, bm: BatchMaker, data: RunData, cfg: DictConfig, X, pred_m: np.ndarray, ctx=None) -> dict[str, Any]:
    """Arbitrary-resolution error against the generator's continuous ground truth."""
    q = M.dense_query(data.template_V, data.F, data.part, data.sphere, int(cfg.eval.dense_levels))
    n_test = len(X)
    k = min(n_test, int(cfg.eval.get("dense_max_meshes") or n_test))
    sel = np.unique(np.linspace(0, n_test - 1, k).round().astype(np.int64))
    gt = np.asarray(data.dense_gt("test", q["face_ids"], q["bary"], rows=sel))
    up = M.barycentric_upsample(pred_m[sel], data.F, q["face_ids"], q["bary"])
    out: dict[str, Any] = {"dense_points": int(len(q["face_ids"])), "dense_meshes": int(len(sel))}
    up_err = M.l2_mm_per_mesh(up, gt)
    mode, dense = "upsampled", up_err
    exclude = {str(m) for m in cfg.eval.get("dense_upsample_methods") or ()}
    if (bool(getattr(model, "continuous", False)) and hasattr(model, "decode") and hasattr(model, "encode")
            and method_name(cfg) not in exclude):
        dec = _decode_dense(model, bm, data, cfg, X, sel, q, ctx)
        dense, mode = M.l2_mm_per_mesh(dec, gt), "decoded"
        out["dense_upsampled_l2_mm"] = float(up_err.mean())
    out["dense_l2_mm"] = float(dense.mean())
    out["dense_l2_mm_median"] = float(np.median(dense))
    out["dense_mode"] = mode
    return out


def _tensor(v, device):
    t = torch.as_tensor(np.asarray(v), device=device) if not isinstance(v, torch.Tensor) else v.to(device)
    return t if t.is_floating_point() else t.long()


def _decode_dense(model, bm: BatchMaker, data: RunData, cfg: DictConfig, X, sel, q, ctx) -> np.ndarray:
    dev = bm.device
    query: dict[str, Any] = {k: _tensor(v, dev) for k, v in q.items()}
    if ctx is not None and hasattr(ctx, "query_from_faces"):
        query.update({k: _tensor(v, dev) for k, v in ctx.query_from_faces(q["face_ids"], q["bary"]).items()})
    corners = query["vertex_ids"]
    b = torch.as_tensor(q["bary"], dtype=torch.float32, device=dev)
    mean_q = sum(bm.mean[corners[:, i]] * b[:, i, None] for i in range(3))
    std_q = sum(bm.std[corners[:, i]] * b[:, i, None] for i in range(3))
    outs = []
    n_pts = actual_points(int(cfg.task.points), data) if bm.sr else None
    with torch.no_grad():
        for bi, idx in enumerate(_chunks(len(sel), int(cfg.eval.batch_size))):
            inputs = paired_inputs(bm, int(cfg.seed), "test", sel[idx], 0, int(cfg.task.points), n_pts) if bm.sr else None
            batch = bm.make(np.asarray(X[sel[idx]]), None, n_pts, inputs=inputs)
            qb = dict(query)
            if bm.sr:
                s = batch["sr"]
                np_s = type(s)(*(np.asarray(getattr(s, f).cpu()) for f in ("sample_ids", "part_offsets", "tri", "bary", "query_ids")))
                qb["sr"] = bm.sampler.locate_queries(np_s, q["part"], q["sphere"]).to_torch(dev)
            y = model.decode(model.encode(batch), qb)
            check_prediction(model, y, (len(idx), len(q["face_ids"]), 3), "decode(code, query) of the dense query")
            check_finite(model, y, "test (dense query)", sel[idx])
            if bm.normalize:
                y = y * std_q + mean_q
            outs.append(y.double().cpu().numpy())
    return np.concatenate(outs)


def write_qualitative(path: Path, pred_m: np.ndarray, target_m: np.ndarray, faces: np.ndarray, points: int) -> None:
    """``qualitative.npz`` (docs/contracts.md): test mesh 0's prediction and ground truth in metres."""
    from data_pipelines.mesh_io import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, pred=np.asarray(pred_m, dtype=np.float32), target=np.asarray(target_m, dtype=np.float32),
                     faces=np.asarray(faces, dtype=np.int64), index=np.int64(0), points=np.int64(points))


def evaluate_model(model: torch.nn.Module, data: RunData, cfg: DictConfig, device: torch.device, ctx=None,
                   out: Path | None = None) -> tuple[dict, dict]:
    """Score ``model`` on the test split → (metrics, timing) dictionaries.

    With ``out``, also writes ``out/qualitative.npz`` (test mesh 0 at the main input size) for the
    report's qualitative figure.
    """
    model.eval()
    progress = progress_enabled(cfg)
    bm = BatchMaker(data, cfg, device)
    X = data.splits["test"]
    res: dict[str, Any] = {"n_test": int(len(X)), "n_vertices": int(data.n_vertices)}
    res.update(param_counts(model))
    res["continuous"] = bool(getattr(model, "continuous", False))
    part_names = data.manifest.get("part_names") or None
    if bm.sr:
        # paired, deterministic inputs: sr_repeats draws per test mesh and point count; per-mesh
        # errors are the means over the repeats (issue 10)
        main, repeats = int(cfg.task.points), sr_repeats(cfg)
        by_points, by_points_median, by_points_per_mesh, by_points_repeats = {}, {}, {}, {}
        main_err = main_batches = main_pred = by_part = None
        main_vertex: list[np.ndarray] = []      # per-vertex errors of every draw at the main size (float32)
        for n in sorted({*map(int, cfg.eval.sr_points), main}):
            errs = []
            for r in range(repeats):
                err, batches, pred = score(model, bm, X, cfg, n, f"eval {n} pts #{r + 1}/{repeats}", progress, "test", r)
                errs.append(err)
                if n == main:
                    if r == 0:
                        main_batches, main_pred = batches, pred   # timing and the qualitative figure: draw 0
                    if len(X):
                        main_vertex.append(M.l2_mm_per_vertex(pred, np.asarray(X, dtype=np.float64)).astype(np.float32))
                        bp = M.l2_mm_by_part(pred, np.asarray(X, dtype=np.float64), data.part, part_names)
                        by_part = bp if by_part is None else {k: by_part[k] + bp[k] for k in bp}
            err = np.mean(errs, axis=0)
            by_points[str(n)] = float(err.mean())
            by_points_median[str(n)] = float(np.median(err))
            by_points_per_mesh[str(n)] = [float(e) for e in err]
            by_points_repeats[str(n)] = [float(e.mean()) for e in errs]
            if n == main:
                main_err = err
        res["l2_mm_by_points"] = {k: by_points[k] for k in map(str, cfg.eval.sr_points)}
        res["l2_mm_by_points_median"] = {k: by_points_median[k] for k in map(str, cfg.eval.sr_points)}
        res["l2_mm_per_mesh_by_points"] = {k: by_points_per_mesh[k] for k in map(str, cfg.eval.sr_points)}
        res["l2_mm_by_points_repeats"] = {k: by_points_repeats[k] for k in map(str, cfg.eval.sr_points)}
        res["points"] = {str(n): actual_points(int(n), data) for n in cfg.eval.sr_points}
        res["sr_inputs"] = {"draw": "per_mesh", "seed": int(cfg.seed), "repeats": repeats,
                            "noise_mm": float(cfg.task.get("noise", 0.0) or 0.0)}
        if by_part is not None:
            res["l2_mm_by_part"] = {k: v / repeats for k, v in by_part.items()}
    else:
        main_err, main_batches, main_pred = score(model, bm, X, cfg, None, "eval", progress)
        main_vertex = [M.l2_mm_per_vertex(main_pred, np.asarray(X, dtype=np.float64))] if len(X) else []
        if len(X):
            res["l2_mm_by_part"] = M.l2_mm_by_part(main_pred, np.asarray(X, dtype=np.float64), data.part, part_names)
    res["test_split"] = test_split_id(data)
    res.update(M.summarize_l2(main_err))
    res.update(M.vertex_stats(main_vertex))
    if out is not None and len(X):
        write_qualitative(Path(out) / "qualitative.npz", main_pred[0], np.asarray(X[0], dtype=np.float64), data.F,
                          int(cfg.task.points) if bm.sr else -1)
    if cfg.eval.get("dense", True) and data.synthetic and data.dense_gt is not None:
        res.update(dense_error(model, bm, data, cfg, X, main_pred, ctx))
    timing = time_inference(
        lambda b: model(b), main_batches, device,
        repeats=int(cfg.eval.timing_repeats), warmup=int(cfg.eval.timing_warmup),
    )
    res["test_set_inference_s"] = timing["median_s"]
    return res, {"inference": timing}


# ------------------------------------------------------------------------------- entry point


def setup_run(cfg: DictConfig, out: Path, data: RunData | None = None, build_method=None):
    """What train and evaluate do before their own work, in this order: determinism and threads,
    device, the run data (refused when the folder's run used other data), seed, the model on the
    device → (device, data, model, ctx)."""
    set_determinism(bool(cfg.train.get("deterministic", True)), cfg.train.get("threads"))
    device = select_device(cfg.train.get("device", "auto"))
    data = data if data is not None else load_run_data(cfg)
    check_run_data(out, data)
    seed_everything(int(cfg.seed))
    model, ctx = build_model(cfg, data, build_method)
    return device, data, model.to(device), ctx


def _converged_of_run(out: Path, cfg: DictConfig, device) -> bool | None:
    """``converged`` from the training history in checkpoints/last.pt (None without one)."""
    from omegaconf import OmegaConf

    from benchmarks.curves import converged_from_config

    last = out / "checkpoints" / "last.pt"
    if not last.is_file():
        return None
    history = (load_checkpoint(last, map_location=device).get("state") or {}).get("history") or []
    return converged_from_config(history, OmegaConf.to_container(cfg.eval, resolve=True))


def load_run_weights(model, run: Path, cfg: DictConfig, device, purpose: str) -> tuple[dict, str]:
    """Load the run's ``eval.checkpoint`` (best | last) into ``model`` after checking that it was
    trained with this config; returns (checkpoint, which)."""
    which = str(cfg.eval.get("checkpoint", "best"))
    path = Path(run) / "checkpoints" / f"{which}.pt"
    if not path.is_file():
        raise UserError(f"{path}: no checkpoint to {purpose}; train first with `python -m benchmarks.train` "
                        "and the same overrides and hydra.run.dir")
    ck = load_checkpoint(path, map_location=device)
    check_fingerprint(ck, cfg, path)
    model.load_state_dict(ck["model"])
    return ck, which


# what train writes into metrics.json about the training itself, kept when a run is re-scored
TRAINING_KEYS = ("epochs_trained", "steps_trained", "best_epoch", "val_l2_mm", "train_s")


def write_seed_aggregate(out: Path, seeds: list[int], per_seed: list[dict]) -> dict:
    """``<out>/metrics.json`` of a multi-seed run: the seeds' metrics combined (means, 95 % t-CIs;
    ``metrics.aggregate_seeds``), and the first seed's qualitative.npz beside it (the report's
    qualitative figure)."""
    from data_pipelines.mesh_io import atomic_path

    agg = M.aggregate_seeds(per_seed)
    agg["seeds"] = list(seeds)
    q = Path(out) / f"seed{seeds[0]}" / "qualitative.npz"
    if q.is_file():
        with atomic_path(Path(out) / "qualitative.npz") as tmp:
            tmp.write_bytes(q.read_bytes())
    agg["seed"] = None
    save_json(Path(out) / "metrics.json", agg)
    return agg


def refresh_seed_aggregate(out: Path, seed: int) -> Path | None:
    """After seed ``seed`` of a multi-seed run was re-scored in ``<run>/seed<k>/``: ``<run>/metrics.json``
    again combines the seeds' files (it kept the old evaluation's numbers, which the report's Table I
    reads while the comparisons read the seeds' files). Returns the refreshed file, or None (not a seed
    of a multi-seed run; a seed not yet evaluated leaves the aggregate as it is, with a warning)."""
    parent = Path(out).parent
    if Path(out).name != f"seed{int(seed)}" or not (parent / "metrics.json").is_file():
        return None
    seeds = read_json(parent / "metrics.json").get("seeds")
    if not isinstance(seeds, list) or int(seed) not in [int(s) for s in seeds]:
        return None
    files = [parent / f"seed{int(s)}" / "metrics.json" for s in seeds]
    hint = f"re-score every seed alike, or `python -m benchmarks.train` with seeds={list(seeds)} re-aggregates"
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        log.warning("%s: not re-aggregated over seeds %s (%s missing); %s", parent / "metrics.json", seeds,
                    ", ".join(missing), hint)
        return None
    # the seeds' last evaluation settings (run.json `eval`): a mean over seeds scored differently means nothing;
    # a seed whose run.json is not `finished` (killed while training or being scored) holds the settings of
    # an evaluation its metrics.json may not have
    recs = [read_json(f.parent / "run.json") if (f.parent / "run.json").is_file() else {} for f in files]
    unfinished = [int(s) for s, r in zip(seeds, recs) if r.get("status") != "finished"]
    if unfinished:
        log.warning("%s: not re-aggregated: seed(s) %s not finished (run.json status); %s", parent / "metrics.json",
                    unfinished, hint)
        return None
    evals = [r.get("eval") for r in recs]
    if any(e is None for e in evals) or any(e != evals[0] for e in evals):
        differ = sorted({k for e in evals if e for k in e if any((x or {}).get(k) != e.get(k) for x in evals)})
        log.warning("%s: not re-aggregated: seeds %s were last scored with different evaluation settings (%s); %s",
                    parent / "metrics.json", seeds, ", ".join(f"eval.{k}" for k in differ) or "not recorded", hint)
        return None
    try:
        write_seed_aggregate(parent, [int(s) for s in seeds], [read_json(f) for f in files])
    except (KeyError, TypeError, ValueError) as exc:     # seeds' metrics of other shapes (older code)
        log.warning("%s: not re-aggregated over seeds %s (%s: %s); %s", parent / "metrics.json", seeds,
                    type(exc).__name__, exc, hint)
        return None
    log.info("re-aggregated %s over seeds %s", parent / "metrics.json", seeds)
    return parent / "metrics.json"


def eval_config(cfg: DictConfig) -> dict:
    """The run's ``eval`` settings as plain data (run.json's record of them)."""
    from omegaconf import OmegaConf

    return OmegaConf.to_container(cfg.eval, resolve=True) if "eval" in cfg else {}


def record_eval_settings(out: Path, cfg: DictConfig) -> None:
    """run.json's ``eval`` := the settings of the evaluation just written (a rerun's "same settings"
    message and the seeds' re-aggregation compare against the last evaluation, not the training's)."""
    path = Path(out) / "run.json"
    if path.is_file() and "eval" in cfg:
        save_json(path, {**read_json(path), "eval": eval_config(cfg)})


def evaluate(cfg: DictConfig, data: RunData | None = None, build_method=None) -> dict:
    """Re-score the checkpoint in the run dir; updates metrics.json and timing.json there: the
    evaluation's keys are replaced, what training wrote (epochs, steps, best epoch, validation L2,
    train_s; per-epoch times, precision) is kept."""
    if cfg.get("seeds"):
        raise UserError(f"seeds={list(cfg.seeds)}: evaluate one seed at a time (seed=<k>, one of them); "
                        "each re-scored seed updates the run's aggregated metrics.json")
    check_settings(cfg)
    out = out_dir(cfg)
    ensure_writable_dir(out)
    attach_log_file(out / "evaluate.log")
    device, data, model, ctx = setup_run(cfg, out, data, build_method)
    extra: dict[str, Any] = {}
    if is_trainable(model):
        ck, which = load_run_weights(model, out, cfg, device, "evaluate")
        extra = {"epochs_trained": int(ck.get("epochs_done", ck.get("epoch", 0))), "checkpoint": which,
                 "converged": _converged_of_run(out, cfg, device)}
    t0 = time.perf_counter()
    res, timing = evaluate_model(model, data, cfg, device, ctx, out=out)
    previous = read_json(out / "metrics.json") if (out / "metrics.json").is_file() else {}
    trained = {k: previous[k] for k in TRAINING_KEYS if k in previous}   # training's, not the checkpoint's
    metrics = {**labels(cfg, data), **extra, **trained, **res, "eval_s": time.perf_counter() - t0}
    old_timing = read_json(out / "timing.json") if (out / "timing.json").is_file() else {}
    timing = {**{k: old_timing[k] for k in ("epochs_s", "train_threads", "precision") if k in old_timing}, **timing,
              "environment": environment_info(device)}
    save_json(out / "metrics.json", metrics)
    save_json(out / "timing.json", timing)
    log.info("L2 %.4f mm (median %.4f) on %d test meshes", metrics["l2_mm_mean"], metrics["l2_mm_median"], metrics["n_test"])
    record_eval_settings(out, cfg)
    refresh_seed_aggregate(out, int(cfg.seed))
    return metrics


@hydra.main(config_path="../conf", config_name="config", version_base=None)
@report_user_errors
def main(cfg: DictConfig) -> None:
    evaluate(cfg)


if __name__ == "__main__":
    check_overrides("config", check_value=check_setting)
    main()
