"""Learning curves (DVCLive) and the convergence rule of a run (issue 10, item 4).

Every trained run logs one row per epoch with DVCLive, DVC's own logger, into ``<run>/dvclive/``:
``plots/metrics/{train_loss,val_l2_mm,lr,epoch_s}.tsv`` (step = epoch, 1-based) and the last
epoch's values in ``dvclive/metrics.json``. The rows are replayed from the checkpoint's history on
resume, so a resumed run's curves hold exactly the epochs its checkpoint holds (no duplicate or
lost rows). ``dvc plots show`` reads the copies the pipeline keeps under ``results/runs/`` (dvc.yaml
declares them as plots); ``converged`` goes into metrics.json, which ``dvc exp show`` lists.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

LIVE_DIR = "dvclive"
CURVES = ("train_loss", "val_l2_mm", "lr", "epoch_s")


def converged(val_l2: Sequence[float], window: float = 0.2, min_rel_improvement: float = 0.02) -> bool | None:
    """Whether validation L2 improved by less than ``min_rel_improvement`` (relative) over the last
    ``window`` fraction of the epochs: ``(best before the window − best overall) / best before``.

    The window holds ``ceil(window · E)`` epochs (at least 1); with fewer than 2 epochs there is no
    "before" and the answer is None (cannot tell). Non-finite values are ignored.
    """
    v = [float(x) for x in val_l2]
    E = len(v)
    if E < 2:
        return None
    k = min(E - 1, max(1, math.ceil(float(window) * E)))
    before = [x for x in v[:E - k] if math.isfinite(x)]
    every = [x for x in v if math.isfinite(x)]
    if not before or not every:
        return None
    b0 = min(before)
    if b0 <= 0:
        return True
    return bool((b0 - min(every)) / b0 < float(min_rel_improvement))


def converged_from_config(history: Sequence[Mapping[str, Any]], eval_cfg: Mapping[str, Any] | None) -> bool | None:
    """``converged`` of a run's history with the rule in ``eval.converged`` (window, min_rel_improvement)."""
    rule = dict((eval_cfg or {}).get("converged") or {})
    return converged([h["val_l2_mm"] for h in history], float(rule.get("window", 0.2)),
                     float(rule.get("min_rel_improvement", 0.02)))


class LiveCurves:
    """Per-epoch DVCLive logging of one run into ``<out>/dvclive`` (see the module docstring)."""

    def __init__(self, out: Path, history: Iterable[Mapping[str, Any]] = ()):
        from dvclive import Live

        # dvcyaml=False / save_dvc_exp=False: the pipeline's dvc.yaml declares the plots; DVCLive
        # must not write into it nor create experiments of its own (it runs inside DVC stages)
        self.live = Live(dir=str(Path(out) / LIVE_DIR), resume=False, report=None, save_dvc_exp=False,
                         dvcyaml=False, monitor_system=False)
        for h in history:
            self.log(h)

    def log(self, entry: Mapping[str, Any]) -> None:
        self.live.step = int(entry["epoch"])
        for name in CURVES:
            if entry.get(name) is not None:
                self.live.log_metric(name, float(entry[name]))
        self.live.next_step()

    def close(self) -> None:
        self.live.end()


def published_curve_dir(run_dir: Path) -> Path | None:
    """Where the pipeline publishes a run's curves, for a run folder in the published layout:
    ``<results>/runs/<task>/<dataset>/<method>[/seed<k>]`` → ``<results>/curves/<task>/<dataset>/
    <method>[/seed<k>]`` (benchmarks/stages/launch.py ``publish_curves``); None outside a ``runs/``."""
    parts = Path(run_dir).parts
    if "runs" not in parts:
        return None
    i = len(parts) - 1 - parts[::-1].index("runs")
    return Path(*parts[:i], "curves", *parts[i + 1:]) if i + 1 < len(parts) else None


def read_curve(run_dir: Path, name: str = "val_l2_mm") -> list[tuple[int, float]]:
    """(epoch, value) rows of one DVCLive curve of a run folder ([] when absent): the run's own
    ``dvclive/`` (a trained run) or, for a published run (metrics.json in git), its published copy,
    so a report regenerated from ``results/…/runs`` draws the same learning curves."""
    path = Path(run_dir) / LIVE_DIR / "plots" / "metrics" / f"{name}.tsv"
    pub = published_curve_dir(Path(run_dir)) if not path.is_file() else None
    if pub is not None:
        # a single-seed run publishes its metrics.json beside its seed folder, its curves inside it
        seeds = sorted(pub.glob(f"seed*/{name}.tsv"))
        path = pub / f"{name}.tsv" if (pub / f"{name}.tsv").is_file() or len(seeds) != 1 else seeds[0]
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    return [(int(r["step"]), float(r[name])) for r in rows if r.get(name) not in (None, "")]
