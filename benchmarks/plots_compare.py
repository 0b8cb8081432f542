"""Figures of the paired comparisons and the learning curves (issue 10).

* ``plot_paired``: the super-resolution / ablation figures — top row: each method's mean L2 over
  the same test meshes and input subsets vs input points; bottom row: the paired difference
  A − B per mesh with its bootstrap 95 % CI (the numbers of tables/comparisons.csv) and the
  verdict; decoder parameter counts in the legend (the ablation is not budget-matched unless the
  ``sis_wo_fusion_matched`` run is there).
* ``plot_learning_curves``: validation L2 per epoch (DVCLive curves), one panel per dataset ×
  task, every trained method; multi-seed runs draw one thin line per seed and their mean.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pandas as pd
from matplotlib.ticker import MaxNLocator

from benchmarks.plots import METHOD_STYLE, plt, save_figure
from benchmarks.paper import METHOD_LABELS

VERDICT_MARK = {"A better": "A", "B better": "B", "no significant difference": "≈"}


def _label(method: str, params) -> str:
    lab = METHOD_LABELS.get(method, method)
    try:
        return f"{lab} ({int(params):,} decoder params)"
    except (TypeError, ValueError):
        return lab


def plot_paired(comp: pd.DataFrame, a: str, bs: Sequence[str], stem: Path, title: str) -> list[Path]:
    """Two rows × one column per dataset (see the module docstring), from the comparisons frame."""
    sel = comp[(comp["task"] == "super_resolution") & (comp["a"] == a) & comp["b"].isin(bs)]
    datasets = list(dict.fromkeys(comp[comp["task"] == "super_resolution"]["dataset"])) or ["(no runs)"]
    fig, axes = plt.subplots(2, len(datasets), figsize=(4.8 * len(datasets), 6.4), squeeze=False,
                             gridspec_kw={"height_ratios": [3, 2]})
    for j, ds in enumerate(datasets):
        top, bot = axes[0, j], axes[1, j]
        g = sel[sel["dataset"] == ds]
        if g.empty:
            for ax in (top, bot):
                ax.text(0.5, 0.5, "missing runs", transform=ax.transAxes, ha="center", va="center", color="red")
            top.set_title(ds)
            continue
        first = g[g["b"] == g["b"].iloc[0]].sort_values("points")
        top.plot(first["points"], first["a_mean"], label=_label(a, first["a_decoder_params"].iloc[0]),
                 **METHOD_STYLE.get(a, {}))
        offsets = np.linspace(-20, 20, max(len(bs), 1))
        for k, b in enumerate(bs):
            gb = g[g["b"] == b].sort_values("points")
            if gb.empty:
                continue
            top.plot(gb["points"], gb["b_mean"], label=_label(b, gb["b_decoder_params"].iloc[0]),
                     **METHOD_STYLE.get(b, {}))
            x = gb["points"].astype(float).to_numpy() + offsets[k]
            y = gb["mean_diff"].to_numpy()
            err = np.vstack([y - gb["ci_low"].to_numpy(), gb["ci_high"].to_numpy() - y])
            style = dict(METHOD_STYLE.get(b, {}))
            style.pop("linestyle", None)
            bot.errorbar(x, y, yerr=err, capsize=3, linestyle="none",
                         label=f"{METHOD_LABELS.get(a, a)} − {METHOD_LABELS.get(b, b)}", **style)
            for xi, yi, v in zip(x, gb["ci_high"].to_numpy(), gb["verdict"]):
                bot.annotate(VERDICT_MARK.get(v, "?"), (xi, yi), textcoords="offset points", xytext=(0, 3),
                             ha="center", fontsize=8)
        n_seeds, n_sub = int(g["n_seeds"].max()), g["n_subsets"].iloc[0]
        top.set_title(f"{ds} ({int(g['n_meshes'].iloc[0])} test meshes × {n_sub} subsets, {n_seeds} seed(s))",
                      fontsize=9)
        top.set_ylabel("mean L2 error (mm)")
        top.grid(alpha=0.3)
        top.legend(fontsize=7)
        bot.axhline(0.0, color="black", linewidth=0.8)
        bot.set_ylabel("paired diff A − B (mm)\n< 0: A better")
        bot.set_xlabel("input points (nominal, full-size template)")
        bot.grid(alpha=0.3)
        bot.legend(fontsize=7)
        pts = sorted(g["points"].astype(int).unique())
        for ax in (top, bot):
            ax.set_xticks(pts)
    profiles = sorted({p for p in sel.get("profile", []) if isinstance(p, str) and p})
    fig.suptitle(f"{title} ({', '.join(profiles) or 'unknown'} profile; error bars: paired bootstrap 95 % CI "
                 "over test meshes; A/B/≈ = verdict)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_learning_curves(curves: Iterable[dict], stem: Path) -> list[Path]:
    """``curves``: dicts with dataset, task, method, converged, seeds → list of [(epoch, val L2)]."""
    curves = list(curves)
    panels = list(dict.fromkeys((c["dataset"], c["task"]) for c in curves)) or [("(no runs)", "")]
    cols = min(2, len(panels))
    rows = (len(panels) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.6 * rows), squeeze=False)
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax in axes.ravel()[len(panels):]:
        ax.set_visible(False)
    for ax, (ds, task) in zip(axes.ravel(), panels):
        for k, c in enumerate(x for x in curves if (x["dataset"], x["task"]) == (ds, task)):
            color = METHOD_STYLE.get(c["method"], {}).get("color", palette[k % len(palette)])
            seeds = [s for s in c["seeds"] if s]
            if not seeds:
                continue
            for s in seeds if len(seeds) > 1 else ():
                ax.plot([e for e, _ in s], [v for _, v in s], color=color, alpha=0.3, linewidth=0.8)
            n = min(len(s) for s in seeds)
            ep = [e for e, _ in seeds[0][:n]]
            mean = np.mean([[v for _, v in s[:n]] for s in seeds], axis=0)
            mark = "" if c.get("converged") is not False else " †"
            ax.plot(ep, mean, color=color, marker="o", markersize=3,
                    label=f"{METHOD_LABELS.get(c['method'], c['method'])}{mark}")
        ax.set_title(f"{ds} — {task.replace('_', '-')}", fontsize=9)
        ax.set_xlabel("epoch")
        ax.set_ylabel("validation L2 (mm)")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no curves", transform=ax.transAxes, ha="center", va="center", color="red")
    fig.suptitle("Learning curves (DVCLive): validation L2 per epoch; † = still improving (not converged)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, stem)
