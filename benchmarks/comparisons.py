"""Paired comparisons of two methods on the same test meshes (issue 10, item 3).

A *record* is one run as the statistics need it (``load_run``: the one reader of run folders):
its labels, seeds and, per seed, the metrics.json of that seed. A comparison of method A with
method B on one dataset, task, metric and point count takes the per-mesh errors of both on the
same meshes (super-resolution: the same input subsets, see ``benchmarks.batches.sr_input_rng``)
and reports the mean paired difference ``a − b`` (negative = A better) with a 95 % CI:

* **paired bootstrap** over test meshes (percentile interval of ``compare.bootstrap`` resamples,
  seeded); with several seeds the bootstrap is nested: each resample draws the seeds and the
  meshes (with replacement, independently) and averages ``D[s, i] = a_s,i − b_s,i`` over both —
  the two-way (crossed) bootstrap, since every seed is scored on the same meshes (Davison &
  Hinkley, *Bootstrap Methods*, 1997, §3.8);
* beside it, the 95 % t interval over seeds of the per-seed mean differences (n/a for one seed).

Verdict: ``A better`` when the bootstrap CI lies below 0, ``B better`` above, else ``no
significant difference``. Timing (``time_s``, test-set inference) has one value per seed: the
unit is the timing repeat (timing.json ``inference.repeats_s``), resampled within each run; a
method with fewer than ``MIN_TIMING_REPEATS`` repeats over its seeds gets no timing verdict.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from data_pipelines.errors import UserError
from data_pipelines.mesh_io import read_json

RECONSTRUCTION, SUPER_RESOLUTION = "reconstruction", "super_resolution"
SR_POINTS = ("500", "1000", "1500")
A_BETTER, B_BETTER, NO_DIFF = "A better", "B better", "no significant difference"
#: Fewer timing repeats of a method (over its seeds) than this give no timing verdict (``n/a: …``): the percentile
#: bootstrap of the median of 3 repeats has a handful of distinct outcomes, and no exact test of 3
#: repeats against 3 can reach p < 0.05 (Mann–Whitney's smallest two-sided p is 0.1; with 5 against
#: 5 it is 0.008).
MIN_TIMING_REPEATS = 5

#: The pairs the paper compares: (task, metric, a, b). Rows whose runs are absent are left out.
PAIRS: tuple[tuple[str, str, str, str], ...] = (
    (RECONSTRUCTION, "l2_mm", "sis", "lsa_small"),
    (RECONSTRUCTION, "l2_mm", "sis", "feastnet"),
    (RECONSTRUCTION, "l2_mm", "sis", "tdeform"),
    (RECONSTRUCTION, "time_s", "sis", "lsa_small"),
    (RECONSTRUCTION, "time_s", "sis", "feastnet"),
    (RECONSTRUCTION, "time_s", "sis", "tdeform"),
    (SUPER_RESOLUTION, "l2_mm", "sis_local", "bci"),
    (SUPER_RESOLUTION, "l2_mm", "sis_local", "sis_wo_fusion"),
    (SUPER_RESOLUTION, "l2_mm", "sis_local", "sis_wo_fusion_matched"),   # budget-matched ablation, if run
)

#: A method of none of these pairs (a user's own) is compared with the paper's method of its task.
PAPER_METHOD = {RECONSTRUCTION: "sis", SUPER_RESOLUTION: "sis_local"}
METRICS = {RECONSTRUCTION: ("l2_mm", "time_s"), SUPER_RESOLUTION: ("l2_mm",)}

COLUMNS = ["dataset", "task", "metric", "points", "a", "b", "n_meshes", "n_seeds", "n_subsets",
           "a_mean", "b_mean", "mean_diff", "ci_low", "ci_high", "seed_ci95", "rel_diff", "verdict",
           "a_decoder_params", "b_decoder_params", "a_converged", "b_converged", "profile", "size",
           "a_run", "b_run"]


@dataclass(frozen=True)
class CompareConfig:
    """``compare`` settings (conf/report.yaml): bootstrap resamples and seed, CI level, the
    "on par" band (relative to the mean L2 of the pair) and the seeds a claim needs."""

    bootstrap: int = 10_000
    seed: int = 0
    level: float = 0.95
    on_par_rel: float = 0.05
    min_seeds: int = 2
    extra_pairs: tuple[tuple[str, str, str, str], ...] = ()   # (task, metric, a, b) beside ``PAIRS``

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any] | None, where: str = "compare") -> "CompareConfig":
        d = dict(d or {})
        unknown = sorted(set(d) - set(cls.__dataclass_fields__))
        if unknown:
            raise UserError(f"{where}: unknown field(s) {', '.join(unknown)}")
        extra = _extra_pairs(d.pop("extra_pairs", None) or (), f"{where}.extra_pairs")
        cfg = cls(**{k: type(getattr(cls, k))(v) for k, v in d.items()}, extra_pairs=extra)
        if cfg.bootstrap < 100 or not 0 < cfg.level < 1 or cfg.on_par_rel < 0 or cfg.min_seeds < 1:
            raise UserError(f"{where}: needs bootstrap ≥ 100, 0 < level < 1, on_par_rel ≥ 0, min_seeds ≥ 1 (got {cfg})")
        return cfg


def _extra_pairs(items: Any, where: str) -> tuple[tuple[str, str, str, str], ...]:
    """``[[task, metric, a, b], ...]`` checked: known task, a metric of that task, two methods."""
    if not isinstance(items, (list, tuple)):
        raise UserError(f"{where}: expected a list of [task, metric, method A, method B], got {items!r}")
    out = []
    for i, it in enumerate(items):
        if not (isinstance(it, (list, tuple)) and len(it) == 4 and all(isinstance(x, str) and x for x in it)):
            raise UserError(f"{where}[{i}]: expected [task, metric, method A, method B] (four names), got {it!r}")
        task, metric, a, b = it
        if task not in METRICS:
            raise UserError(f"{where}[{i}]: task {task!r} is not one of {', '.join(METRICS)}")
        if metric not in METRICS[task]:
            raise UserError(f"{where}[{i}]: metric {metric!r} is not one of {task}'s: {', '.join(METRICS[task])}")
        if a == b:
            raise UserError(f"{where}[{i}]: compares {a!r} with itself")
        out.append((task, metric, a, b))
    return tuple(out)


def pairs_for(records: Iterable["PairedRun"], cfg: "CompareConfig") -> list[tuple[str, str, str, str]]:
    """The paper's ``PAIRS``; then every other method found (a user's own) against the paper's method
    of its task (``PAPER_METHOD``, each metric of ``METRICS``); then ``cfg.extra_pairs`` — each once."""
    known = {m for _, _, a, b in PAIRS for m in (a, b)}
    pairs = list(PAIRS)
    for r in records:
        if r.method not in known and r.task in PAPER_METHOD:
            pairs += [(r.task, metric, r.method, PAPER_METHOD[r.task]) for metric in METRICS[r.task]]
    pairs += list(cfg.extra_pairs)
    return list(dict.fromkeys(pairs))


# --------------------------------------------------------------------------------------------
# records: the one reader of run folders
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PairedRun:
    """One run as a paired comparison reads it (``load_run``): labels, seeds, its folder, the (aggregate) metrics and one metrics dict per seed."""

    dataset: str
    size: str
    profile: str
    task: str
    method: str
    seeds: tuple[int, ...]
    path: str
    metrics: Mapping[str, Any]
    per_seed: tuple[Mapping[str, Any], ...]
    timing: tuple[Mapping[str, Any] | None, ...] = field(default=())



def _profile(m: Mapping[str, Any]) -> str:
    from benchmarks.tables import profile_name

    return profile_name(m)      # with the variant: runs of two variants never pair


def load_run(path: Path, metrics: Mapping[str, Any] | None = None, labels: Mapping[str, str] | None = None) -> PairedRun:
    """The record of the run folder ``path`` (``metrics``: its metrics.json, if already read;
    ``labels``: task / dataset / method the caller knows from the layout, used where metrics.json
    has none).

    A multi-seed run (``seeds: [..]`` in metrics.json) has one folder per seed, ``seed<k>/``,
    each with its own metrics.json (and timing.json); both layouts give one entry per seed.
    """
    path = Path(path)
    m = dict(metrics) if metrics is not None else read_json(path / "metrics.json")
    if not isinstance(m, dict):
        raise UserError(f"{path / 'metrics.json'}: expected a JSON object")
    seeds = m.get("seeds")
    if seeds:
        per_seed, timing = [], []
        for s in seeds:
            sub = path / f"seed{int(s)}"
            if not (sub / "metrics.json").is_file():
                raise UserError(f"{path / 'metrics.json'}: lists seed {s} but {sub / 'metrics.json'} is missing")
            per_seed.append(read_json(sub / "metrics.json"))
            timing.append(read_json(sub / "timing.json") if (sub / "timing.json").is_file() else None)
        seeds_t = tuple(int(s) for s in seeds)
    else:
        per_seed = [m]
        timing = [read_json(path / "timing.json") if (path / "timing.json").is_file() else None]
        seeds_t = (int(m["seed"]),) if m.get("seed") is not None else ()
    lab = lambda k: str(m.get(k) or (labels or {}).get(k) or "")  # noqa: E731
    return PairedRun(lab("dataset"), lab("size"), _profile(m), lab("task"), lab("method"), seeds_t, str(path), m,
                     tuple(per_seed), tuple(timing))


# --------------------------------------------------------------------------------------------
# per-mesh values and identity checks
# --------------------------------------------------------------------------------------------
def per_mesh(rec: PairedRun, metric: str, points: str | None, other: PairedRun) -> np.ndarray:
    """(seeds, meshes) errors of ``rec``; a missing field is an error naming both runs."""
    rows = []
    for s, m in zip(rec.seeds or (None,), rec.per_seed):
        if points is None:
            v, field_name = m.get("l2_mm_per_mesh"), "l2_mm_per_mesh"
        else:
            v = (m.get("l2_mm_per_mesh_by_points") or {}).get(points)
            field_name = f"l2_mm_per_mesh_by_points[{points!r}]"
        if not isinstance(v, list) or not v:
            raise UserError(f"cannot compare {rec.path} with {other.path}: {rec.path} has no per-mesh errors "
                            f"(field {field_name}{f', seed {s}' if s is not None else ''}); re-evaluate it with "
                            "`python -m benchmarks.evaluate` and the run's overrides")
        rows.append(np.asarray(v, dtype=np.float64))
    if len({len(r) for r in rows}) != 1:
        raise UserError(f"{rec.path}: seeds have different numbers of test meshes ({[len(r) for r in rows]})")
    return np.stack(rows)


def check_comparable(a: PairedRun, b: PairedRun) -> None:
    """Same dataset, size, profile, task, seeds, test split and SR input subsets, or one UserError
    naming both runs and what differs."""
    def differ(what: str, va: Any, vb: Any) -> None:
        raise UserError(f"cannot compare {a.path} with {b.path}: {what} differ ({va!r} vs {vb!r})")

    for what in ("dataset", "size", "profile", "task"):
        if getattr(a, what) != getattr(b, what):
            differ(f"{what}s", getattr(a, what), getattr(b, what))
    if a.seeds != b.seeds:
        differ("seeds (the test input subsets depend on them)", list(a.seeds), list(b.seeds))
    for s, ma, mb in zip(a.seeds or (None,), a.per_seed, b.per_seed):
        at = f" (seed {s})" if s is not None else ""
        if ma.get("n_test") != mb.get("n_test"):
            differ(f"test-set sizes{at}", ma.get("n_test"), mb.get("n_test"))
        if ma.get("test_split") and mb.get("test_split") and ma["test_split"] != mb["test_split"]:
            differ(f"test splits{at}", ma["test_split"], mb["test_split"])
        if a.task == SUPER_RESOLUTION:
            ia, ib = ma.get("sr_inputs"), mb.get("sr_inputs")
            if ia is None or ib is None:
                missing = a.path if ia is None else b.path
                raise UserError(f"cannot compare {a.path} with {b.path}: {missing} has no 'sr_inputs' (its test "
                                "subsets are unknown: evaluated before paired inputs); re-evaluate it with "
                                "`python -m benchmarks.evaluate` and the run's overrides")
            if ia != ib:
                differ(f"test input subsets{at} (sr_inputs: seed, repeats, noise)", ia, ib)


# --------------------------------------------------------------------------------------------
# statistics
# --------------------------------------------------------------------------------------------
def paired_bootstrap(D: np.ndarray, n_boot: int = 10_000, seed: int = 0, level: float = 0.95,
                     chunk: int = 1000) -> tuple[float, float, float]:
    """(mean, ci_low, ci_high) of the mean of ``D`` (seeds × meshes paired differences).

    Each resample draws S seeds and M meshes with replacement (independently) and averages D over
    the drawn rows and columns; the interval is the percentile interval at ``level``.
    """
    D = np.atleast_2d(np.asarray(D, dtype=np.float64))
    S, M = D.shape
    if not np.isfinite(D).all():
        raise UserError("paired differences contain non-finite values")
    rng = np.random.default_rng(int(seed))
    stats = np.empty(int(n_boot))
    for start in range(0, int(n_boot), chunk):
        n = min(chunk, int(n_boot) - start)
        cm = rng.multinomial(M, np.full(M, 1.0 / M), size=n).astype(np.float64)            # (n, M)
        cs = rng.multinomial(S, np.full(S, 1.0 / S), size=n).astype(np.float64) if S > 1 else np.ones((n, 1))
        stats[start:start + n] = np.einsum("bs,sm,bm->b", cs, D, cm) / (S * M)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(stats, [a, 1.0 - a])
    return float(D.mean()), float(lo), float(hi)


def seed_t_halfwidth(per_seed_means: Sequence[float], level: float = 0.95) -> float:
    """Half-width of the t interval over seeds; NaN (n/a) for fewer than 2 seeds."""
    x = np.asarray(per_seed_means, dtype=np.float64)
    if len(x) < 2:
        return math.nan
    from scipy.stats import t

    return float(t.ppf(0.5 + level / 2.0, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))


def verdict(ci_low: float, ci_high: float) -> str:
    if not (math.isfinite(ci_low) and math.isfinite(ci_high)):
        return "n/a"
    if ci_high < 0:
        return A_BETTER
    if ci_low > 0:
        return B_BETTER
    return NO_DIFF


def timing_repeats(a: PairedRun, b: PairedRun) -> int | None:
    """Timing repeats of the method with fewer, over all its seeds (None where a timing.json has none)."""
    def total(r: PairedRun) -> int | None:
        counts = [len(((t or {}).get("inference") or {}).get("repeats_s") or []) for t in (r.timing or (None,))]
        return sum(counts) if counts and min(counts) > 0 else None

    ta, tb = total(a), total(b)
    return None if ta is None or tb is None else min(ta, tb)


def _timing_bootstrap(a: PairedRun, b: PairedRun, cfg: CompareConfig) -> tuple[float, float, float, list[float]]:
    """Inference time: per seed, median of A's repeats − median of B's; repeats resampled within
    each run (and seeds across, when several)."""
    rep_a, rep_b, diffs = [], [], []
    for ma, mb, ta, tb in zip(a.per_seed, b.per_seed, a.timing or (None,) * len(a.per_seed),
                              b.timing or (None,) * len(b.per_seed)):
        va, vb = ma.get("test_set_inference_s"), mb.get("test_set_inference_s")
        if va is None or vb is None:
            raise UserError(f"cannot compare {a.path} with {b.path}: field 'test_set_inference_s' missing")
        diffs.append(float(va) - float(vb))
        ra = ((ta or {}).get("inference") or {}).get("repeats_s")
        rb = ((tb or {}).get("inference") or {}).get("repeats_s")
        rep_a.append(ra)
        rep_b.append(rb)
    if any(r is None for r in rep_a + rep_b):
        if len(diffs) < 2:   # one seed and no repeats: no interval
            return float(np.mean(diffs)), math.nan, math.nan, diffs
        m, lo, hi = paired_bootstrap(np.asarray(diffs)[:, None], cfg.bootstrap, cfg.seed, cfg.level)
        return m, lo, hi, diffs
    rng = np.random.default_rng(cfg.seed)
    S, n = len(diffs), int(cfg.bootstrap)
    per = np.empty((n, S))
    for s in range(S):
        ra, rb = np.asarray(rep_a[s], float), np.asarray(rep_b[s], float)
        per[:, s] = (np.median(ra[rng.integers(0, len(ra), (n, len(ra)))], axis=1)
                     - np.median(rb[rng.integers(0, len(rb), (n, len(rb)))], axis=1))
    if S > 1:
        pick = rng.integers(0, S, (n, S))
        stats = np.take_along_axis(per, pick, axis=1).mean(axis=1)
    else:
        stats = per[:, 0]
    q = (1.0 - cfg.level) / 2.0
    lo, hi = np.quantile(stats, [q, 1.0 - q])
    return float(np.mean(diffs)), float(lo), float(hi), diffs


def compare_pair(a: PairedRun, b: PairedRun, metric: str, points: str | None,
                 cfg: CompareConfig = CompareConfig()) -> dict[str, Any]:
    """One row of the comparisons table (see ``COLUMNS``)."""
    check_comparable(a, b)
    n_seeds = max(1, len(a.seeds))
    if metric == "time_s":
        mean, lo, hi, diffs = _timing_bootstrap(a, b, cfg)
        a_mean = float(np.mean([m["test_set_inference_s"] for m in a.per_seed]))
        b_mean = float(np.mean([m["test_set_inference_s"] for m in b.per_seed]))
        n_meshes = a.per_seed[0].get("n_test")
        seed_diffs = diffs
        n_subsets = ""
    elif metric == "l2_mm":
        A, B = per_mesh(a, metric, points, b), per_mesh(b, metric, points, a)
        if A.shape != B.shape:
            raise UserError(f"cannot compare {a.path} with {b.path}: per-mesh errors have shapes {A.shape} vs {B.shape}")
        D = A - B
        mean, lo, hi = paired_bootstrap(D, cfg.bootstrap, cfg.seed, cfg.level)
        a_mean, b_mean = float(A.mean()), float(B.mean())
        n_meshes = int(D.shape[1])
        seed_diffs = list(D.mean(axis=1))
        n_subsets = int(a.per_seed[0]["sr_inputs"]["repeats"]) if points is not None else ""
    else:
        raise ValueError(f"unknown metric {metric!r}")
    v = verdict(lo, hi)
    reps = timing_repeats(a, b) if metric == "time_s" else None
    if reps is not None and reps < MIN_TIMING_REPEATS:
        v = f"n/a: {reps} timing repeats (seeds × eval.timing_repeats), fewer than {MIN_TIMING_REPEATS}"
    return _row(a, b, metric, points, n_meshes=n_meshes, n_seeds=n_seeds, n_subsets=n_subsets, a_mean=a_mean,
                b_mean=b_mean, mean_diff=mean, ci_low=lo, ci_high=hi,
                seed_ci95=seed_t_halfwidth(seed_diffs, cfg.level), verdict=v)


def _row(a: PairedRun, b: PairedRun, metric: str, points: str | None, **stats: Any) -> dict[str, Any]:
    """A comparisons row: the pair's labels, counts and runs around ``stats`` (means, difference,
    intervals, verdict, n_*); ``rel_diff`` = mean_diff over the two means' average."""
    ref = (stats["a_mean"] + stats["b_mean"]) / 2.0
    return {
        "dataset": a.dataset, "task": a.task, "metric": metric, "points": int(points) if points else "",
        "a": a.method, "b": b.method, **stats, "rel_diff": stats["mean_diff"] / ref if ref else math.nan,
        "a_decoder_params": a.metrics.get("decoder_params"), "b_decoder_params": b.metrics.get("decoder_params"),
        "a_converged": a.metrics.get("converged"), "b_converged": b.metrics.get("converged"),
        "profile": a.profile, "size": a.size, "a_run": a.path, "b_run": b.path,
    }


def comparisons_frame(records: Iterable[PairedRun], cfg: CompareConfig = CompareConfig(),
                      pairs: Sequence[tuple[str, str, str, str]] | None = None) -> pd.DataFrame:
    """Every pair of ``pairs`` (default: ``pairs_for(records, cfg)``) whose two runs are among
    ``records``, per dataset (and point count)."""
    records = list(records)
    if pairs is None:
        pairs = pairs_for(records, cfg)
    by_key = {}
    for r in records:
        by_key[(r.task, r.dataset, r.method)] = r
    datasets = list(dict.fromkeys(r.dataset for r in records))
    for task, metric, ma, mb in cfg.extra_pairs:    # asked for by name: a typo must not vanish silently
        gone = [m for m in (ma, mb) if not any((task, ds, m) in by_key for ds in datasets)]
        if gone:
            print(f"warning: compare.extra_pairs [{task}, {metric}, {ma}, {mb}]: no {task} run of "
                  f"{' or '.join(gone)} among the runs (methods with {task} runs: "
                  f"{', '.join(sorted({r.method for r in records if r.task == task})) or 'none'}); no row for it",
                  file=sys.stderr)
    rows = []
    for ds in datasets:
        for task, metric, ma, mb in pairs:
            a, b = by_key.get((task, ds, ma)), by_key.get((task, ds, mb))
            if a is None or b is None:
                continue
            for p in (SR_POINTS if task == SUPER_RESOLUTION else (None,)):
                if a.seeds != b.seeds:   # nothing to pair seed by seed: the row says so, the report goes on
                    rows.append(unpaired_row(a, b, metric, p, f"n/a: seeds differ ({list(a.seeds)} vs {list(b.seeds)})"))
                else:
                    rows.append(compare_pair(a, b, metric, p, cfg))
    return pd.DataFrame(rows, columns=COLUMNS)


def unpaired_row(a: PairedRun, b: PairedRun, metric: str, points: str | None, why: str) -> dict[str, Any]:
    """A comparisons row for two runs that cannot be paired (e.g. trained with different seeds):
    each run's own mean, no difference interval, ``verdict`` = ``why``."""
    def mean(r: PairedRun, other: PairedRun) -> float:
        if metric == "time_s":
            return float(np.mean([m.get("test_set_inference_s", math.nan) for m in r.per_seed]))
        return float(per_mesh(r, metric, points, other).mean())
    a_mean, b_mean = mean(a, b), mean(b, a)
    return _row(a, b, metric, points, n_meshes=a.per_seed[0].get("n_test"),
                n_seeds=min(max(1, len(a.seeds)), max(1, len(b.seeds))), n_subsets="", a_mean=a_mean, b_mean=b_mean,
                mean_diff=a_mean - b_mean, ci_low=math.nan, ci_high=math.nan, seed_ci95=math.nan, verdict=why)


# --------------------------------------------------------------------------------------------
# writers
# --------------------------------------------------------------------------------------------
def write_comparisons(df: pd.DataFrame, out_dir: Path, cfg: CompareConfig = CompareConfig()) -> list[Path]:
    """comparisons.csv (full precision) and comparisons.md (rounded, one table per dataset × task)."""
    from benchmarks import paper
    from benchmarks.tables import _write_text, markdown_table, write_csv

    out_dir = Path(out_dir)
    lab = lambda m: paper.METHOD_LABELS.get(m, m)  # noqa: E731
    seeds = sorted({int(n) for n in df["n_seeds"]}) if len(df) else []
    profiles = sorted({p for p in df["profile"] if p}) if len(df) else []
    md = [
        "# Paired comparisons — method A vs method B on the same test meshes\n",
        (f"**{', '.join(profiles) or 'unknown'} profile; {', '.join(map(str, seeds)) or '?'} seed(s).** " if len(df) else "")
        + "`diff` = mean over test meshes (and seeds) of A − B per mesh: negative = A better. L2 in mm, "
        f"time in s (test-set inference). `{int(cfg.level * 100)} % CI` = paired bootstrap over test meshes "
        f"({cfg.bootstrap:,} resamples, seed {cfg.seed}; nested over seeds when there are several; timing: "
        "over the timing repeats); `CI over seeds` = t interval of the per-seed mean differences (n/a for one "
        "seed). Super-resolution: every method sees the same input subsets (`subsets` draws per mesh and "
        "point count). † = a run still improving (not converged, see learning_curves.png). Verdict: "
        f"`{A_BETTER}` / `{B_BETTER}` when the bootstrap CI (`{int(cfg.level * 100)} % CI`) excludes 0, else "
        f"`{NO_DIFF}`; the CI over seeds is shown beside it, not used (with few seeds it is wide).\n",
    ]
    for (ds, task), g in df.groupby(["dataset", "task"], sort=False):
        md.append(f"## {ds} — {task.replace('_', '-')}\n")
        header = ["metric", "points", "A", "B", "A mean", "B mean", "diff (A − B)", f"{int(cfg.level * 100)} % CI",
                  "CI over seeds", "meshes", "seeds", "subsets", "verdict"]
        rows = []
        for r in g.itertuples():
            dag = lambda m, c, p: f"{lab(m)}{'' if c is not False else ' †'}" + (  # noqa: E731
                f" ({int(p):,} dec. params)" if task == SUPER_RESOLUTION and p is not None and not _isnan(p) else "")
            dec = 3 if r.metric == "l2_mm" else 4
            rows.append([r.metric, str(r.points) if r.points != "" else "—",
                         dag(r.a, r.a_converged, r.a_decoder_params), dag(r.b, r.b_converged, r.b_decoder_params),
                         f"{r.a_mean:.{dec}f}", f"{r.b_mean:.{dec}f}", f"{r.mean_diff:+.{dec}f}",
                         f"[{r.ci_low:+.{dec}f}, {r.ci_high:+.{dec}f}]" if math.isfinite(r.ci_low) else "n/a",
                         f"± {r.seed_ci95:.{dec}f}" if math.isfinite(r.seed_ci95) else "n/a",
                         str(r.n_meshes), str(r.n_seeds), str(r.n_subsets) if r.n_subsets != "" else "—", r.verdict])
        md.append(markdown_table(header, rows, "lrllrrrrrrrrl"))
    if not len(df):
        md.append("_no pair of runs to compare_\n")
    return [write_csv(df, out_dir / "comparisons.csv"), _write_text(out_dir / "comparisons.md", "\n".join(md))]


def _isnan(x: Any) -> bool:
    try:
        return math.isnan(float(x))
    except (TypeError, ValueError):
        return True
