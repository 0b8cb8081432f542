"""Training entry point (SPEC §5), followed by evaluation (SPEC §6).

    python -m benchmarks.train dataset=synth_face method=sis task=reconstruction profile=quick \
        seed=2 hydra.run.dir=runs/x

Run folder (``hydra.run.dir``, or ``out_dir`` when set):
    .hydra/                 resolved config, overrides (Hydra)
    train.log               log
    run.json                config fingerprint + status (running | finished)
    checkpoints/last.pt     after every epoch: model, optimiser, scheduler, RNG states, history
    checkpoints/best.pt     model with the lowest validation L2 so far
    dvclive/                learning curves (DVCLive; benchmarks/curves.py): train_loss, val_l2_mm, lr, epoch_s
    metrics.json            results (no wall time except keys ending in _s, no paths, no machine)
    timing.json             inference timing protocol details, per-epoch times, device, threads, versions

Resume: rerunning with the same folder continues from last.pt (same config required; train.epochs
may be raised to extend a run). A folder holding another config's run is an error.
"""
from __future__ import annotations

if __name__ == "__main__":   # before torch: glibc reads malloc tunables only at start (benchmarks/allocator.py)
    from benchmarks.allocator import reexec_tuned

    reexec_tuned()

import inspect
import logging
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from benchmarks.batches import BatchMaker, actual_points
from benchmarks.curves import LiveCurves, converged_from_config
from benchmarks.fastpath import check_precision, forward_loss
from benchmarks.evaluate import (
    attach_log_file,
    check_fingerprint,
    data_identity,
    eval_config,
    evaluate_model,
    is_trainable,
    labels,
    out_dir,
    progress_enabled,
    score,
    refresh_seed_aggregate,
    setup_run,
    write_seed_aggregate,
)
from benchmarks.rundata import RunData
from benchmarks.runtime import (
    config_diff,
    config_for_fingerprint,
    ensure_writable_dir,
    defer_hydra_output_subdir,
    environment_info,
    fingerprint,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    save_hydra_files,
    resolve_precision,
    set_rng_state,
)
from benchmarks.settings import check_setting, check_settings
from data_pipelines.cli import check_overrides
from data_pipelines.errors import UserError, report_user_errors
from data_pipelines.mesh_io import save_json

log = logging.getLogger("benchmarks")


class TrainingDiverged(UserError):
    """The loss became NaN or Inf."""


# ------------------------------------------------------------------------------- pieces


def param_groups(model: torch.nn.Module, weight_decay: float, no_decay: str = "per_vertex") -> list[dict]:
    """Weight decay on every trainable parameter except those named by
    ``model.no_weight_decay(no_decay)`` (``train.no_decay``; a method of one's own may take no rule)."""
    excluded = set()
    if hasattr(model, "no_weight_decay"):
        takes_rule = len(inspect.signature(model.no_weight_decay).parameters) > 0
        excluded = set(model.no_weight_decay(no_decay) if takes_rule else model.no_weight_decay())
    named = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    unknown = excluded - {n for n, _ in named}
    if unknown:
        raise ValueError(f"no_weight_decay() names unknown parameters: {sorted(unknown)[:5]}")
    decay = [p for n, p in named if n not in excluded]
    no_decay = [p for n, p in named if n in excluded]
    groups = [{"params": decay, "weight_decay": float(weight_decay)}]
    if no_decay:
        groups.append({"params": no_decay, "weight_decay": 0.0})
    return groups


def make_loss(cfg: DictConfig, data: RunData, device: torch.device):
    """loss(pred, target) in model space: L1 + γ·Laplacian (methods.losses)."""
    from methods.losses import make_loss as build

    return build(
        kind=str(cfg.train.laplacian),
        weight=float(cfg.train.laplacian_weight),
        faces=data.F,
        n_vertices=data.n_vertices,
        device=device,
    )


def _holds_only_logs(out: Path) -> bool:
    """Nothing in ``out`` but its ``train.log`` (Hydra's job log is written before the task runs)."""
    return not out.exists() or (out.is_dir() and all(p.is_file() and p.name == "train.log" for p in out.iterdir()))


def _remove_run_dir(out: Path, cfg: DictConfig | None = None) -> None:
    """Remove a run folder this call made (config + logs only), closing our log handlers into it,
    and the empty folders above it up to ``paths.runs`` (or the cwd)."""
    import shutil

    for h in list(log.handlers):
        if isinstance(h, logging.FileHandler) and Path(h.baseFilename).parent == out.resolve():
            log.removeHandler(h)
            h.close()
    shutil.rmtree(out, ignore_errors=True)
    # and the folders made for it that are now empty (runs/<profile>/<dataset>/<task>/<method>/), up to
    # paths.runs when the run lies under it (it may be outside the cwd), else up to the cwd
    parent, stop = out.resolve().parent, Path.cwd().resolve()
    runs = Path(str(cfg.paths.runs)).resolve() if cfg is not None and cfg.get("paths") and cfg.paths.get("runs") else None
    if runs is not None and runs in out.resolve().parents:
        stop = runs
    for _ in range(4):
        if parent == stop or stop not in parent.parents or not parent.is_dir() or any(parent.iterdir()):
            break
        try:
            parent.rmdir()
        except OSError:      # a parallel seed made its folder there meanwhile
            break
        parent = parent.parent


def _check_run_dir(out: Path, cfg: DictConfig) -> None:
    """Refuse a folder that holds another config's run (run.json or a checkpoint)."""
    run_json = out / "run.json"
    if run_json.is_file():
        import json

        try:
            prev = json.loads(run_json.read_text())
        except Exception:
            raise UserError(f"{run_json}: unreadable; remove the folder or choose another hydra.run.dir") from None
        if prev.get("fingerprint") != fingerprint(cfg):
            diff = config_diff(prev.get("config", {}), config_for_fingerprint(cfg))
            if prev.get("status") == "failed":
                # a failed run holds nothing to resume or report: the new config replaces it (train.log stays)
                log.warning("%s held a failed run of a different config (%s; it failed with %s): replacing it",
                            out, "; ".join(d.replace("(checkpoint)", "(before)") for d in diff[:8]),
                            prev.get("error", "an error"))
                _clear_failed_run(out)
                return
            raise UserError(
                f"{out}: holds a {prev.get('status', 'previous')} run of a different config "
                f"({'; '.join(d.replace('(checkpoint)', '(folder)') for d in diff[:8])}); "
                "choose another hydra.run.dir (hydra.sweep.dir for a -m sweep; or out_dir) or delete that folder"
            )
        if prev.get("status") == "finished":
            changed = config_diff({"eval": prev.get("eval", {})}, {"eval": eval_config(cfg)})
            settings = (f" with changed settings ({'; '.join(d.replace('(checkpoint)', '(before)') for d in changed)})"
                        if changed else " (same settings)")
            done = _finished_epochs(out)
            if done is not None and done < int(cfg.train.epochs):   # train.epochs is not in the fingerprint
                log.warning("%s holds this config's finished run of %d epochs: training it on to train.epochs=%d "
                            "(from last.pt), then evaluating it%s; metrics.json is rewritten",
                            out, done, int(cfg.train.epochs), settings)
            else:
                log.warning("%s holds this config's finished run: re-evaluating it%s; metrics.json is rewritten",
                            out, settings)


def _clear_failed_run(out: Path) -> None:
    """Everything of a failed run but its train.log (the new run's log goes on below it)."""
    import shutil

    for p in out.iterdir():
        if p.name == "train.log":
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def _finished_epochs(out: Path) -> int | None:
    """Epochs a finished run in ``out`` trained (its metrics.json), None when it does not say."""
    import json

    try:
        n = json.loads((out / "metrics.json").read_text()).get("epochs_trained")
    except Exception:
        return None
    return int(n) if isinstance(n, (int, float)) else None


def _write_run_json(out: Path, cfg: DictConfig, status: str, data: RunData, error: str | None = None) -> None:
    """run.json: the run's fingerprint and ``status`` — running (or killed: resumable), finished, or
    failed (``error`` says why; a run of another config may replace it, see ``_check_run_dir``)."""
    rec = {"fingerprint": fingerprint(cfg), "status": status, "config": config_for_fingerprint(cfg),
           "data": data_identity(data), "eval": eval_config(cfg)}
    if error is not None:
        rec["error"] = (error.splitlines() or [""])[0][:500]     # the first line, as the error line shows it
    save_json(out / "run.json", rec)


# ------------------------------------------------------------------------------- training


def train(cfg: DictConfig, data: RunData | None = None, build_method=None, evaluate: bool = True,
          aggregate_parent: bool = True) -> dict:
    """Train (unless the method has nothing to train), evaluate, write metrics.json; return metrics.
    ``evaluate=False`` stops after training (checkpoints written): a parallel seed worker does that,
    and the evaluation, inference timing included, runs afterwards alone (``train_seeds``).
    A seed of a multi-seed run trained or re-scored on its own refreshes the run's aggregate
    (``evaluate.refresh_seed_aggregate``); ``train_seeds`` writes it itself (``aggregate_parent=False``)."""
    out = out_dir(cfg)
    fresh = _holds_only_logs(out)
    try:
        # before anything is written (train.epochs=0 would publish an untrained model); a value from a
        # config file gets here past the command-line check, into the folder Hydra made: removed
        check_settings(cfg)
        check_precision(cfg.train.get("precision", "fp32"))
        if not cfg.get("seeds"):
            ensure_writable_dir(out)
    except UserError:
        if fresh:
            _remove_run_dir(out, cfg)
        raise
    if cfg.get("seeds"):
        return train_seeds(cfg, data, build_method)
    lock = _lock_run_dir(out)       # refused: the folder is the other process's, left as it is
    try:
        metrics = _train_locked(cfg, out, fresh, data, build_method, evaluate)
    finally:
        if lock is not None:
            os.close(lock)
    if evaluate and aggregate_parent and "stopped_after_epoch" not in metrics:
        refresh_seed_aggregate(out, int(cfg.seed))
    return metrics


def _lock_run_dir(out: Path) -> int | None:
    """An exclusive advisory lock on the run folder itself (flock on its descriptor: no file is
    written), held while this process trains there: the same run or sweep started twice at once
    (resubmitted while still running) is refused instead of two processes writing one checkpoint.
    None where the platform has no flock on folders (unguarded, as before)."""
    try:
        import fcntl

        fd = os.open(out, os.O_RDONLY)
    except (ImportError, OSError):
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise UserError(f"{out}: another process is training in this folder (the same run or sweep started twice?); "
                        "wait for it to end, or choose another hydra.run.dir (hydra.sweep.dir for a -m sweep)") from None
    except OSError:          # a file system without flock on folders (some network mounts): unguarded
        os.close(fd)
        return None
    return fd


def _train_locked(cfg: DictConfig, out: Path, fresh: bool, data, build_method, evaluate: bool) -> dict:
    try:
        attach_log_file(out / "train.log")
        _check_run_dir(out, cfg)
        save_hydra_files(cfg, out)
        device, data, model, ctx = setup_run(cfg, out, data, build_method)
    except UserError:
        if fresh:      # refused before anything was trained: leave no run-like folder behind
            _remove_run_dir(out, cfg)
        raise
    finished_before = _status(out) == "finished"
    try:
        return _train_and_evaluate(model, data, cfg, device, ctx, out, evaluate)
    except Exception as exc:   # not KeyboardInterrupt: an interrupted run stays 'running', to be resumed
        if not finished_before:   # a finished run stays finished (its metrics hold) when a rerun fails
            _write_run_json(out, cfg, "failed", data, error=f"{type(exc).__name__}: {exc}")
        raise


def _status(out: Path) -> str | None:
    """run.json's status in ``out`` (None: no readable run.json)."""
    import json

    try:
        return json.loads((out / "run.json").read_text()).get("status")
    except Exception:
        return None


def _train_and_evaluate(model, data: RunData, cfg: DictConfig, device, ctx, out: Path, evaluate: bool) -> dict:
    if not is_trainable(model):
        if not evaluate:
            return {"trained_epochs": 0}
        _write_run_json(out, cfg, "running", data)     # trainable: _fit writes it once a checkpoint to resume is read

    info: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    if is_trainable(model):
        info = _fit(model, data, cfg, device, out)
        if info.get("stopped"):
            return {"stopped_after_epoch": info["epochs_done"]}
        if not evaluate:
            return {"trained_epochs": info["epochs_done"]}
        which = str(cfg.eval.get("checkpoint", "best"))
        path = out / "checkpoints" / f"{which}.pt"
        if path.is_file():
            model.load_state_dict(load_checkpoint(path, map_location=device)["model"])
        extra = {
            "epochs_trained": info["epochs_done"],
            "steps_trained": info["steps_done"],
            "best_epoch": info["best_epoch"],
            "val_l2_mm": info["best_val"],
            "converged": converged_from_config(info["history"], eval_config(cfg)),   # issue 10 (benchmarks/curves.py)
            "checkpoint": which if path.is_file() else "final",
            "train_s": info["train_s"],
        }
    else:
        if getattr(model, "trainable", True) is False:
            log.info("%s has no trainable parameters: evaluation only", type(model).__name__)
        else:   # a method meant to learn whose weights are not nn.Parameters would be scored untrained
            log.warning("%s has no trainable parameters (and does not declare trainable = False): evaluated "
                        "untrained; wrap its weights in nn.Parameter if it should learn", type(model).__name__)
        extra = {"epochs_trained": 0, "converged": None, "train_s": 0.0}
    t0 = time.perf_counter()
    res, timing = evaluate_model(model, data, cfg, device, ctx, out=out)
    extra["eval_s"] = time.perf_counter() - t0
    metrics = {**labels(cfg, data), **extra, **res}
    timing["environment"] = environment_info(device)
    timing["epochs_s"] = info.get("epoch_times", [])
    if info.get("epoch_threads"):   # the training processes' threads (parallel seeds: 1 each), not this one's
        timing["train_threads"] = sorted(set(int(t) for t in info["epoch_threads"]))
    if info.get("precision"):
        timing["precision"] = info["precision"]     # train.precision as resolved here, with its reason
    save_json(out / "metrics.json", metrics)
    save_json(out / "timing.json", timing)
    _write_run_json(out, cfg, "finished", data)
    log.info("done: L2 %.4f mm (median %.4f), %s", metrics["l2_mm_mean"], metrics["l2_mm_median"], out)
    return metrics


LR_SCHEDULES = ("exponential", "cosine")


def make_scheduler(opt: torch.optim.Optimizer, tc: DictConfig) -> torch.optim.lr_scheduler.LRScheduler:
    """The per-epoch learning-rate schedule of ``train.lr_schedule``.

    ``exponential`` (SPEC §5, the paper's): lr · lr_decay^e in epoch e (0-based).
    ``cosine`` (SGDR without restarts, Loshchilov & Hutter 2017): lr_min·lr + (lr − lr_min·lr) ·
    (1 + cos(π e / E)) / 2 over the run's E = train.epochs; ``lr_decay`` is not used.
    """
    kind = str(tc.get("lr_schedule", "exponential"))
    if kind == "exponential":
        return torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=float(tc.lr_decay))
    if kind == "cosine":
        lr_min = float(tc.get("lr_min", 0.0))     # in [0, 1]: benchmarks.settings
        return torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=int(tc.epochs), eta_min=lr_min * float(tc.lr))
    raise UserError(f"train.lr_schedule={kind!r}: unknown; one of {', '.join(LR_SCHEDULES)}")


def check_schedule_epochs(scheduler_state: dict, tc: DictConfig, path: Path) -> None:
    """A cosine schedule spans its T_max epochs: a run resumed with other epochs would jump mid-curve."""
    was = scheduler_state.get("T_max")   # only CosineAnnealingLR holds one
    if was is not None and int(was) != int(tc.epochs):
        raise UserError(
            f"{path}: trained with train.lr_schedule=cosine over {was} epochs; train.epochs={int(tc.epochs)} "
            "would change the schedule mid-run; keep train.epochs or use another hydra.run.dir"
        )


def _fit(model, data: RunData, cfg: DictConfig, device: torch.device, out: Path) -> dict[str, Any]:
    tc = cfg.train
    ck_dir = out / "checkpoints"
    last_path, best_path = ck_dir / "last.pt", ck_dir / "best.pt"
    fp = fingerprint(cfg)
    opt = torch.optim.Adam(param_groups(model, float(tc.weight_decay), str(tc.get("no_decay", "per_vertex"))),
                           lr=float(tc.lr))
    sched = make_scheduler(opt, tc)
    loss_fn = make_loss(cfg, data, device)
    chosen = resolve_precision(tc.get("precision", "fp32"), device)   # auto → bf16 only where native and faster
    precision = chosen["precision"]
    bm = BatchMaker(data, cfg, device)
    X = data.splits["train"]
    Xval = data.splits["val"]
    N, B = len(X), int(tc.batch_size)
    steps = math.ceil(N / B)
    if tc.get("steps_per_epoch"):
        steps = min(steps, int(tc.steps_per_epoch))
    epochs = int(tc.epochs)
    max_steps = int(tc.max_steps) if tc.get("max_steps") else None
    n_train_pts = actual_points(int(cfg.task.points), data) if bm.sr else None

    state = {"epochs_done": 0, "steps_done": 0, "best_val": None, "best_epoch": None, "history": [],
             "train_s": 0.0, "epoch_times": [], "epoch_threads": []}
    if last_path.is_file():
        ck = load_checkpoint(last_path, map_location=device)
        check_fingerprint(ck, cfg, last_path)
        check_schedule_epochs(ck["scheduler"], tc, last_path)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        set_rng_state(ck["rng"])
        state.update(ck["state"])
        if state["epochs_done"] > epochs:
            raise UserError(
                f"{last_path}: holds {state['epochs_done']} epochs, more than train.epochs={epochs}; "
                "raise train.epochs or use another hydra.run.dir"
            )
        log.info("resuming from %s after epoch %d", last_path, state["epochs_done"])
        before = sorted(set(state["epoch_threads"]))
        if before and before != [torch.get_num_threads()] and state["epochs_done"] < epochs:   # epochs to train yet
            log.warning("resuming with %d thread(s) a run whose epochs so far trained with %s: torch splits reductions "
                        "by thread, so it will match neither uninterrupted run (set train.threads to resume alike)",
                        torch.get_num_threads(), before)
    _write_run_json(out, cfg, "running", data)
    live = LiveCurves(out, state["history"])   # learning curves (DVCLive), replayed from the checkpoint

    progress = progress_enabled(cfg)
    stop_after = tc.get("stop_after_epoch")
    val_inputs: dict = {}   # SR validation inputs: drawn once per mesh (paired, deterministic), reused every epoch
    for epoch in range(state["epochs_done"], epochs):
        if max_steps is not None and state["steps_done"] >= max_steps:
            break
        t0 = time.perf_counter()
        lr_epoch = float(opt.param_groups[0]["lr"])   # the rate this epoch trains with (logged)
        model.train()
        perm = np.random.default_rng([int(cfg.seed), epoch]).permutation(N)
        total, count = 0.0, 0
        bar = tqdm(range(steps), desc=f"epoch {epoch + 1}/{epochs}", disable=not progress, file=sys.stderr, leave=False)
        for step in bar:
            if max_steps is not None and state["steps_done"] >= max_steps:
                break
            idx = perm[step * B:(step + 1) * B]
            rng = np.random.default_rng([int(cfg.seed), epoch, step, 1]) if bm.sr else None
            batch = bm.make(np.asarray(X[idx]), rng, n_train_pts)
            pred, loss = forward_loss(model, batch, loss_fn, precision, device)   # train.precision (fastpath)
            if not torch.isfinite(loss):
                if state["steps_done"] == 0 and not bool(torch.isfinite(pred).all()):
                    # the initial weights already give NaN/Inf: the method's bug, not the learning rate
                    name = getattr(model, "method_name", type(model).__name__)
                    raise UserError(f"method {name}: forward(batch) returned NaN or Inf "
                                    f"({int((~torch.isfinite(pred)).sum())} of {pred.numel()} values) at the first "
                                    "training step, before any update (its initial weights; not train.lr); "
                                    "nothing was saved")
                raise TrainingDiverged(
                    f"training diverged: loss is {loss.item()} at epoch {epoch + 1}, step {step + 1} "
                    f"(train.lr={tc.lr}); nothing was saved for this epoch, best.pt is unchanged"
                )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            state["steps_done"] += 1
            total += float(loss.detach()) * len(idx)
            count += len(idx)
            bar.set_postfix(loss=f"{total / count:.4f}")
        sched.step()
        model.eval()
        val_err, _, _ = score(model, bm, Xval, cfg, int(cfg.task.points) if bm.sr else None, "val",
                              split="val", cache=val_inputs)
        val = float(val_err.mean())
        dt = time.perf_counter() - t0
        state["train_s"] += dt
        state["epochs_done"] = epoch + 1
        state["history"].append({"epoch": epoch + 1, "train_loss": total / max(count, 1), "val_l2_mm": val,
                                 "lr": lr_epoch, "epoch_s": dt})
        live.log(state["history"][-1])
        log.info("epoch %d/%d loss %.5f val L2 %.4f mm (%.1f s)", epoch + 1, epochs, total / max(count, 1), val, dt)
        if math.isfinite(val) and (state["best_val"] is None or val < state["best_val"]):
            state["best_val"], state["best_epoch"] = val, epoch + 1
            save_checkpoint(best_path, {"model": model.state_dict(), "epoch": epoch + 1, "val_l2_mm": val, "fingerprint": fp,
                                        "config": config_for_fingerprint(cfg)})
        state["epoch_times"].append(dt)
        state["epoch_threads"].append(torch.get_num_threads())   # timing.json train_threads: what trained it
        save_checkpoint(last_path, {
            "model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
            "rng": rng_state(), "state": state, "fingerprint": fp, "config": config_for_fingerprint(cfg),
            "epoch": epoch + 1,
        })
        if stop_after is not None and epoch + 1 >= int(stop_after) and epoch + 1 < epochs:
            log.info("stopping after epoch %d (train.stop_after_epoch)", epoch + 1)
            live.close()
            return {**state, "stopped": True}
    live.close()
    return {**state, "precision": chosen}


# ------------------------------------------------------------------------------- multi-seed


def seed_config(cfg: DictConfig, seed: int, out: Path) -> DictConfig:
    """The single-seed run of a multi-seed config: ``seed``, no ``seeds``, folder ``<out>/seed<k>``."""
    sub = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    sub.seed, sub.seeds, sub.out_dir = seed, None, str(out / f"seed{seed}")
    return sub


def _train_only(container: dict) -> dict:
    """A parallel seed worker (a fresh process): train one seed, leave the evaluation to the parent."""
    logging.basicConfig()    # a stderr handler: the seed's INFO log (attach_log_file) reaches the stage's output too
    return train(OmegaConf.create(container), evaluate=False)


def train_seeds_in_parallel(cfg: DictConfig, seeds: list[int], out: Path, workers: int) -> dict | None:
    """Train the seeds in ``workers`` processes of ``threads // workers`` threads each (``train.seed_workers``).

    Why: on a few CPU cores a small model's step does not use two threads well; two 1-thread
    processes train ~1.4× as many epochs per second as one 2-thread process (measured on 2 AMD EPYC
    cores, LSA-small synth_body study size: 2 runs in 37 s against 2 × 25.8 s; 3 runs in 58.7 s
    against 3 × 25.8 s). Each seed is still one deterministic run (seeded, fixed thread count);
    it differs in the last bits from a run with another thread count, as any run does. Training
    only: the caller then evaluates every seed alone, so the inference timing sees a quiet machine.
    Returns ``{"stopped_after_epoch": …}`` when a worker stopped early (train.stop_after_epoch).
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    total = int(cfg.train.get("threads") or torch.get_num_threads())
    per_worker = max(1, total // workers)
    jobs = [OmegaConf.to_container(seed_config(cfg, s, out), resolve=True) for s in seeds]
    for job in jobs:
        job["train"]["threads"] = per_worker
    log.info("training seeds %s in %d processes of %d thread(s) (train.seed_workers)", seeds, workers, per_worker)
    # spawn: a fork of a process that has run torch can deadlock in its thread pools
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        for m in pool.map(_train_only, jobs):
            if "stopped_after_epoch" in m:
                return m
    return None


def train_seeds(cfg: DictConfig, data: RunData | None = None, build_method=None) -> dict:
    """One run per seed in ``<out>/seed<k>/``; metrics.json holds means and 95 % t-CIs.

    ``train.seed_workers`` > 1 trains the seeds in parallel processes first (``train_seeds_in_parallel``);
    the loop below then finds each seed trained (checkpoints/last.pt holds every epoch) and evaluates it."""
    out = out_dir(cfg)
    seeds = [int(s) for s in cfg.seeds]
    workers = min(int(cfg.train.get("seed_workers") or 1), len(seeds))
    if workers > 1 and build_method is None:    # a custom builder (tests, notebooks) stays in this process
        stopped = train_seeds_in_parallel(cfg, seeds, out, workers)
        if stopped:
            return stopped
    if data is None and build_method is None:   # loaded (its files verified) once for every seed
        from benchmarks.rundata import load_run_data

        fresh = _holds_only_logs(out)
        try:
            data = load_run_data(cfg)
        except UserError:
            if fresh:          # refused before any seed ran: no run-like folder left behind
                _remove_run_dir(out, cfg)
            raise
    per_seed = []
    for s in seeds:
        m = train(seed_config(cfg, s, out), data, build_method, aggregate_parent=False)
        if "stopped_after_epoch" in m:
            return m
        per_seed.append(m)
    # the job's own .hydra/ (each seed has one too): a sweep's job folder says what it ran; written
    # only now, after every seed's folder check, so another config's saved files are never overwritten
    save_hydra_files(cfg, out)
    return write_seed_aggregate(out, seeds, per_seed)


@hydra.main(config_path="../conf", config_name="config", version_base=None)
@report_user_errors
def _hydra_main(cfg: DictConfig) -> None:
    train(cfg)


def main() -> None:
    from benchmarks.rundata import check_data_present

    check_overrides("config", before_submit=check_data_present, check_value=check_setting)
    sys.argv = [sys.argv[0]] + defer_hydra_output_subdir(sys.argv[1:])
    _hydra_main()


if __name__ == "__main__":
    main()
