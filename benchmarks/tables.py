"""Result tables: build pandas frames from runs' metrics.json and write CSV / Markdown / LaTeX.

All writers are atomic (``data_pipelines.mesh_io.atomic_path``). CSV holds plain numbers at full
precision (missing values are empty cells and the row's ``status`` says ``missing``); Markdown and
LaTeX are the human views of the same frame (fixed decimals, ✓/✗, the word "missing").
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from benchmarks import paper
from data_pipelines.mesh_io import atomic_path

MISSING = "missing"
SR_POINTS = ("500", "1000", "1500")
SR_METHODS = ("sis_local", "sis_wo_fusion", "bci")

TABLE1_COLUMNS = [
    "dataset", "method", "continuous", "l2_mm", "time_s", "params",
    "paper_l2_mm", "paper_time_s", "paper_params",
    "l2_mm_ci95", "l2_mm_ci95_seeds", "n_seeds", "converged", "l2_mm_median", "l2_mm_std",
    "l2_mm_vertex_median", "l2_mm_vertex_std", "dense_l2_mm", "dense_mode", "dense_upsampled_l2_mm",
    "total_params", "n_test", "budget_target", "budget_deviation_pct",
    "paper_dataset", "paper_continuous", "paper_hardware", "profile", "device", "status", "run_dir",
]
SR_COLUMNS = ["dataset", "method", "points", "l2_mm", "l2_mm_ci95", "l2_mm_ci95_seeds", "n_seeds", "sr_repeats",
              "converged", "decoder_params", "n_test", "profile", "status", "run_dir"]


# --------------------------------------------------------------------------------------------
# statistics and metric access
# --------------------------------------------------------------------------------------------
def ci95(values: Sequence[float] | None) -> float:
    """Half-width of the 95 % confidence interval of the mean (Student t), NaN below 2 values."""
    if values is None:
        return math.nan
    x = np.asarray(list(values), dtype=np.float64)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return math.nan
    from scipy.stats import t

    return float(t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))


def _num(value: Any) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        return math.nan
    return out


def profile_name(metrics: Mapping[str, Any], variant: bool = True) -> str:
    """The profile a run used (``metrics['profile']`` is a name or a config node with ``name``),
    with its variant (conf/variant/, ``metrics['variant']``) where recorded: ``study (paper variant)``
    — the label every table and plot carries. ``variant=False``: the profile's name alone."""
    prof = metrics.get("profile")
    if isinstance(prof, Mapping):
        prof = prof.get("name")
    if prof in (None, ""):
        return ""
    var = metrics.get("variant")
    return f"{prof} ({var} variant)" if variant and var not in (None, "") else str(prof)


def device_name(metrics: Mapping[str, Any], timing: Mapping[str, Any] | None = None) -> str:
    """Where the timing was measured: the run's timing.json ``environment`` (CUDA device name, or
    ``cpu (<n> threads)``), else a ``device`` field in metrics.json, else ''."""
    env = (timing or {}).get("environment") or {}
    if env.get("cuda_device"):
        return str(env["cuda_device"])
    if env.get("device"):
        threads = env.get("threads")
        return f"{env['device']} ({threads} threads)" if threads else str(env["device"])
    dev = metrics.get("device")
    return str(dev) if dev else ""


def sr_point_value(metrics: Mapping[str, Any], points: str) -> tuple[float, float]:
    """(L2 mm, CI95 half-width) at a nominal point count from ``l2_mm_by_points``.

    Each entry is a number or an object with ``mean`` / ``l2_mm_mean`` and optionally
    ``per_mesh`` / ``l2_mm_per_mesh`` (then the CI is computed from the per-mesh values).
    """
    entry = (metrics.get("l2_mm_by_points") or {}).get(points)
    if isinstance(entry, Mapping):
        mean = _num(entry.get("l2_mm_mean", entry.get("mean")))
        per_mesh = entry.get("l2_mm_per_mesh", entry.get("per_mesh"))
        return mean, ci95(per_mesh)
    per_mesh = (metrics.get("l2_mm_per_mesh_by_points") or {}).get(points)   # seed-averaged for seeds=[..]
    return _num(entry), ci95(per_mesh)


def seeds_ci(metrics: Mapping[str, Any], key: str = "l2_mm_mean", points: str | None = None) -> float:
    """95 % t half-width over seeds (``<key>_ci95`` of a seeds=[..] run); NaN (n/a) for one seed."""
    v = metrics.get(f"{key}_ci95")
    if points is not None:
        v = (v or {}).get(points) if isinstance(v, Mapping) else None
    return _num(v) if metrics.get("seeds") and len(metrics["seeds"]) > 1 else math.nan


def sr_repeats_of(metrics: Mapping[str, Any]) -> float:
    """Input subsets per test mesh and point count (``sr_inputs.repeats``; a per-seed list for seeds=[..])."""
    inp = metrics.get("sr_inputs")
    inp = inp[0] if isinstance(inp, list) and inp else inp
    return _num(inp.get("repeats")) if isinstance(inp, Mapping) else math.nan


def n_seeds(metrics: Mapping[str, Any]) -> int:
    return len(metrics.get("seeds") or []) or (1 if metrics else 0)


def dagger(converged: Any) -> str:
    """† after a run that was still improving (``converged`` false)."""
    return " †" if converged is False else ""


# --------------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """One training/evaluation run: its identity and its metrics (None = missing)."""

    task: str
    dataset: str
    method: str
    run_dir: str
    metrics: Mapping[str, Any] | None
    timing: Mapping[str, Any] | None = None


def table1_frame(runs: Iterable[Run]) -> pd.DataFrame:
    """Table I (reconstruction): one row per dataset × method, ours beside the paper's."""
    rows = []
    for run in runs:
        m = run.metrics or {}
        ref = paper.paper_row(run.dataset, run.method)
        per_mesh = m.get("l2_mm_per_mesh")
        rows.append({
            "dataset": run.dataset,
            "method": run.method,
            "continuous": bool(m["continuous"]) if "continuous" in m else (ref.continuous if ref else None),
            "l2_mm": _num(m.get("l2_mm_mean")),
            "time_s": _num(m.get("test_set_inference_s")),
            "params": _num(m.get("decoder_params")),
            "paper_l2_mm": ref.l2_mm if ref else math.nan,
            "paper_time_s": ref.time_s if ref else math.nan,
            "paper_params": ref.params if ref else math.nan,
            # over test meshes (seed-averaged per-mesh errors) and, beside it, over seeds (n/a for one)
            "l2_mm_ci95": ci95(per_mesh),
            "l2_mm_ci95_seeds": seeds_ci(m),
            "n_seeds": n_seeds(m),
            "converged": m.get("converged"),
            "l2_mm_median": _num(m.get("l2_mm_median")),
            "l2_mm_std": _num(m.get("l2_mm_std")),
            # over every vertex of every test mesh: COMA's "mean ± std | median" (peers §4.1)
            "l2_mm_vertex_median": _num(m.get("l2_mm_vertex_median")),
            "l2_mm_vertex_std": _num(m.get("l2_mm_vertex_std")),
            "dense_l2_mm": _num(m.get("dense_l2_mm")),
            "dense_mode": m.get("dense_mode", ""),
            # the baseline: barycentric upsampling of the method's own template-resolution output
            "dense_upsampled_l2_mm": _num(m.get("dense_upsampled_l2_mm",
                                                m.get("dense_l2_mm") if m.get("dense_mode") == "upsampled" else None)),
            "total_params": _num(m.get("total_params")),
            "n_test": m.get("n_test", len(per_mesh) if per_mesh is not None else math.nan),
            **budget_deviation(m),
            "paper_dataset": ref.dataset if ref else (paper.paper_dataset(run.dataset) or ""),
            "paper_continuous": ref.continuous if ref else None,
            "paper_hardware": paper.HARDWARE if ref else "",
            "profile": profile_name(m),
            "device": device_name(m, run.timing),
            "status": "ok" if run.metrics is not None else MISSING,
            "run_dir": run.run_dir,
        })
    df = pd.DataFrame(rows, columns=TABLE1_COLUMNS)
    for col in ("params", "paper_params", "total_params", "n_test"):
        df[col] = df[col].astype("Int64") if df[col].notna().all() else df[col]
    return df


def super_resolution_frame(runs: Iterable[Run], points: Sequence[str] = SR_POINTS) -> pd.DataFrame:
    """Super-resolution: one row per dataset × method × nominal input points."""
    rows = []
    for run in runs:
        m = run.metrics or {}
        n_test = m.get("l2_mm_per_mesh")
        for p in points:
            l2, ci = sr_point_value(m, p)
            rows.append({
                "dataset": run.dataset, "method": run.method, "points": int(p),
                "l2_mm": l2, "l2_mm_ci95": ci, "l2_mm_ci95_seeds": seeds_ci(m, "l2_mm_by_points", p),
                "n_seeds": n_seeds(m), "sr_repeats": sr_repeats_of(m),
                "converged": m.get("converged"), "decoder_params": _num(m.get("decoder_params")),
                "n_test": len(n_test) if n_test is not None else math.nan,
                "profile": profile_name(m),
                "status": "ok" if run.metrics is not None and math.isfinite(l2) else MISSING,
                "run_dir": run.run_dir,
            })
    return pd.DataFrame(rows, columns=SR_COLUMNS)


QUALITY_FIRST = ["dataset", "part", "name", "method", "vertices", "faces", "flips"]


def quality_frame(quality: Mapping[str, Any]) -> pd.DataFrame:
    """Parameterisation quality, one row per dataset × part, from each dataset's quality.json.

    ``quality`` maps dataset → the parsed quality.json: a list of per-part dicts, or a dict with
    a ``parts`` list. Nested dicts are flattened with ``_`` (``angle_error_deg`` → ``…_mean``).
    """
    rows = []
    for dataset, q in quality.items():
        parts = q.get("parts", q) if isinstance(q, Mapping) else q
        if isinstance(parts, Mapping):  # {part name: {...}}
            parts = [{"name": k, **v} for k, v in parts.items()]
        for i, part in enumerate(parts):
            row = {"dataset": dataset, "part": part.get("part", part.get("part_id", i))}
            row.update(_flatten(part, skip=("part", "part_id")))
            rows.append(row)
    df = pd.DataFrame(rows)
    first = [c for c in QUALITY_FIRST if c in df.columns]
    return df[first + [c for c in df.columns if c not in first]]


def _flatten(d: Mapping[str, Any], prefix: str = "", skip: Sequence[str] = ()) -> dict:
    out = {}
    for k, v in d.items():
        if k in skip:
            continue
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, f"{key}_"))
        elif isinstance(v, (list, tuple)):
            continue  # per-face arrays etc. are not table material
        else:
            out[key] = v
    return out


# --------------------------------------------------------------------------------------------
# writers
# --------------------------------------------------------------------------------------------
def write_csv(df: pd.DataFrame, path: Path) -> Path:
    """CSV with plain numbers at 10 significant digits; NaN → empty cell."""
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, float_format="%.10g", lineterminator="\n")
    return Path(path)


def fmt_number(value: Any, decimals: int = 3) -> str:
    """Human cell: fixed decimals, ``missing`` for NaN/None."""
    if value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA:
        return MISSING
    if isinstance(value, (bool, np.bool_)):
        return "✓" if value else "✗"
    if isinstance(value, (int, np.integer)):
        return f"{int(value):,}"
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if v and abs(v) < 0.5 * 10 ** -decimals:   # would print as 0.000: two significant digits instead
            return f"{v:.2g}"
        return f"{v:.{decimals}f}"
    return str(value)


def fmt_int(value: Any) -> str:
    """Counts: 18856.0 → '18,856'; NaN → missing."""
    v = _num(value)
    return MISSING if math.isnan(v) else f"{int(round(v)):,}"


def fmt_params_k(value: Any) -> str:
    """The paper's style: 378000 → 378K."""
    v = _num(value)
    return MISSING if math.isnan(v) else f"{v / 1000:.0f}K"


NOT_IN_PAPER = "–"


def fmt_paper(value: Any, params: bool = False) -> str:
    """A paper column's cell: the paper's value, or ``–`` where the paper has none (a method or
    dataset of the user's own; ``missing`` is for runs we lack)."""
    if math.isnan(_num(value)):
        return NOT_IN_PAPER
    return fmt_params_k(value) if params else fmt_number(value)


def fmt_mean_ci(mean: Any, ci: Any, decimals: int = 3) -> str:
    m, c = _num(mean), _num(ci)
    if math.isnan(m):
        return MISSING
    return f"{m:.{decimals}f} ± {c:.{decimals}f}" if math.isfinite(c) else f"{m:.{decimals}f}"


def _count_phrase(values, noun: str) -> str:
    """'1 seed' / '3 seeds' / '1–3 seeds' from a column of counts (NaN ignored)."""
    v = sorted({int(x) for x in pd.to_numeric(pd.Series(list(values)), errors="coerce").dropna()})
    if not v:
        return f"unknown {noun}s"
    k = f"{v[0]}" if len(v) == 1 else f"{v[0]}–{v[-1]}"
    return f"{k} {noun}{'' if v == [1] else 's'}"


def budget_deviation(m: Mapping[str, Any]) -> dict[str, float]:
    """``budget_target`` of a run and its count's deviation from it in % (NaN: no target recorded,
    or nothing learned — BCI)."""
    target = _num(m.get("budget_target"))
    key = "total_params" if m.get("budget_count") == "total" else "decoder_params"
    counted = _num(m.get(key))
    dev = 100.0 * (counted - target) / target if target > 0 and counted > 0 else math.nan
    return {"budget_target": target, "budget_deviation_pct": dev}


def off_budget(row: Any) -> bool:
    """A learned method whose parameter count misses its run's budget by more than the solver's tolerance."""
    from methods.budget import TOLERANCE

    dev = getattr(row, "budget_deviation_pct", math.nan)
    return bool(np.isfinite(dev) and abs(dev) > 100.0 * TOLERANCE)


def off_budget_sentence(df: pd.DataFrame) -> str:
    """'**Off the parameter budget (‡):** …' for the rows ``off_budget`` flags (a user's own method)."""
    from methods.budget import TOLERANCE

    if df.empty or "budget_deviation_pct" not in df.columns:
        return ""
    rows = [r for r in df.itertuples() if off_budget(r)]
    if not rows:
        return ""
    names = "; ".join(f"{paper.METHOD_LABELS.get(r.method, r.method)} on {r.dataset} ({r.budget_deviation_pct:+.1f} % "
                      f"of {fmt_int(r.budget_target)})" for r in rows)
    return (f"**Off the parameter budget (‡, beyond ±{100 * TOLERANCE:g} %):** {names} — not a matched-budget "
            "comparison; size the method to `params` (README, \"Adding your own method\").\n")


def not_converged_sentence(df: pd.DataFrame) -> str:
    """'**Still improving at their last epoch (†, not converged):** …' for the runs with converged false."""
    if df.empty or not {"converged", "dataset", "method"} <= set(df.columns):
        return ""
    runs = df[df["converged"].map(lambda v: v is False or v is np.False_)][["dataset", "method"]].drop_duplicates()
    if runs.empty:
        return ""
    names = ", ".join(f"{paper.METHOD_LABELS.get(m, m)} on {d}" for d, m in runs.itertuples(index=False))
    return (f"**Still improving at their last epoch (†, not converged):** {names} — their numbers are not final "
            "and comparisons with them are provisional.\n")


def fmt_seeds_ci(ci: Any, n: Any) -> str:
    """The over-seeds CI cell: '± x (n seeds)' or 'n/a (1 seed)' — never a number for one seed."""
    c, k = _num(ci), int(_num(n)) if math.isfinite(_num(n)) else 0
    return f"± {c:.3f} ({k} seeds)" if k > 1 and math.isfinite(c) else f"n/a ({k or '?'} seed{'s' if k != 1 else ''})"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]], align: str | None = None) -> str:
    """A GitHub-flavoured Markdown table; ``align`` is one char per column (l/r/c)."""
    align = align or "l" * len(header)
    marks = {"l": ":---", "r": "---:", "c": ":---:"}
    esc = lambda s: str(s).replace("|", "\\|")  # noqa: E731
    lines = ["| " + " | ".join(esc(h) for h in header) + " |",
             "|" + "|".join(marks[a] for a in align) + "|"]
    lines += ["| " + " | ".join(esc(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def latex_escape(text: Any) -> str:
    s = str(text)
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("$", r"\$"), ("#", r"\#"),
                 ("_", r"\_"), ("{", r"\{"), ("}", r"\}"), ("~", r"\textasciitilde{}"), ("^", r"\^{}")):
        s = s.replace(a, b)
    return s.replace("±", r"$\pm$").replace("✓", r"\checkmark").replace("✗", r"$\times$")


def _write_text(path: Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def profile_label(df: pd.DataFrame) -> str:
    """E.g. 'quick profile, procedural data' from the frame's profile and dataset columns."""
    profiles = sorted({p for p in df.get("profile", pd.Series(dtype=str)).dropna() if p})
    prof = f"{profiles[0]} profile" if len(profiles) == 1 else (
        f"mixed profiles ({', '.join(profiles)})" if profiles else "unknown profile")
    kinds = {"procedural" if str(d).startswith("synth_") else "real" for d in df["dataset"].unique()}
    return f"{prof}, {' and '.join(sorted(kinds, reverse=True))} data"


# -- Table I --------------------------------------------------------------------------------
def paper_columns_sentence(datasets: Sequence[str]) -> str:
    """What the paper columns are, for the datasets of this table: a procedural dataset stands in for
    the paper's (other data), a real loader reads the paper's own dataset (our split and hardware)."""
    real = [paper.dataset_relation(d) for d in datasets if d in paper.REAL_DATASET]
    none = [d for d in datasets if paper.paper_dataset(d) is None]
    stand = ", ".join(f"{k} ↔ {v}" for k, v in paper.PAPER_DATASET.items())
    if not real and not none:    # procedural data only
        return (f"Paper columns: {paper.CITATION}; measured on the **real** dataset named in the header ({stand}) "
                f"on {paper.HARDWARE}. They are context for scale, not the same data or hardware.\n")
    parts = [f"Paper columns: {paper.CITATION}, on the **real** dataset named in the header, on {paper.HARDWARE}."]
    if any(d in paper.PAPER_DATASET for d in datasets):
        parts.append(f"Our procedural datasets only stand in for it ({stand}): context for scale, "
                     "not the same data or hardware.")
    if real:
        parts.append(f"Here on the paper's own dataset ({', '.join(real)}), with our split, profile and hardware: "
                     "errors compare where the profile is the paper's, times only as ratios.")
    if none:
        parts.append(f"No paper values for {', '.join(none)} (not a dataset of the paper).")
    return " ".join(parts) + "\n"


def _paper_header(paper_ds: str) -> str:
    return f"paper ({paper_ds}, RTX 2080Ti)" if paper_ds != NOT_IN_PAPER else "paper"


def write_table1(df: pd.DataFrame, out_dir: Path) -> list[Path]:
    """table1.csv / .md / .tex from ``table1_frame``."""
    out_dir = Path(out_dir)
    label = profile_label(df)
    devices = sorted({d for d in df["device"] if d})
    ours = f"ours ({label}{', ' + ', '.join(devices) if devices else ''})"
    blocks = [(ds, df[df["dataset"] == ds]) for ds in df["dataset"].unique()]

    md = [
        "# Table I — mesh reconstruction (L2 error, inference time, decoder parameters)\n",
        f"**{label}**{'; our times on ' + ', '.join(devices) if devices else ''}. Our columns: test-set mean "
        "per-vertex L2 error in mm ± 95 % CI over test meshes (of the seed-averaged per-mesh errors); `± seeds` = 95 % t "
        "interval over seeds of the per-seed means (n/a for one seed); † = still improving at its last epoch (not "
        "converged, see `claims.md` and `plots/learning_curves.png`); wall time to infer the whole test set in "
        "seconds (median of repeats after a warm-up batch, data loading excluded), decoder "
        "parameter count, ✓/✗ = decodes at arbitrary resolution. `dense L2` = error against the "
        "generator's continuous ground truth at denser points (1 level of midpoint subdivision of the "
        "template faces): `decoded` = the continuous method decoded there; `upsampled` = barycentric "
        "upsampling of the method's own template-resolution output (the baseline every method gets).\n",
        f"**{_count_phrase(df['n_seeds'], 'seed')} per run.** Paired differences between methods: `comparisons.md`.\n",
        not_converged_sentence(df),
        off_budget_sentence(df),
        paper_columns_sentence([ds for ds, _ in blocks]),
    ]
    tex = [
        "% Table I — generated by `python -m benchmarks.report`; needs \\usepackage{booktabs,amssymb}",
        r"\begin{tabular}{llcrrrrrr}",
        r"\toprule",
    ]
    for i, (ds, block) in enumerate(blocks):
        paper_ds = next((p for p in block["paper_dataset"] if p), paper.paper_dataset(ds) or "–")
        ph = _paper_header(paper_ds)
        header = ["method", "arbitrary res.", "L2 (mm)", "± seeds", "dense L2 decoded (mm)", "dense L2 upsampled (mm)",
                  "time (s)", "params",
                  f"{ph} L2 (mm)", f"{ph} time (s)", f"{ph} params"]
        rows = [[paper.METHOD_LABELS.get(r.method, r.method) + dagger(r.converged) + (" ‡" if off_budget(r) else ""),
                 fmt_number(r.continuous),
                 fmt_mean_ci(r.l2_mm, r.l2_mm_ci95), fmt_seeds_ci(r.l2_mm_ci95_seeds, r.n_seeds),
                 fmt_number(r.dense_l2_mm) if r.dense_mode == "decoded" else "n/a",
                 "n/a" if r.status == "ok" and not r.dense_mode else fmt_number(r.dense_upsampled_l2_mm),
                 fmt_number(r.time_s), fmt_int(r.params),
                 fmt_paper(r.paper_l2_mm), fmt_paper(r.paper_time_s), fmt_paper(r.paper_params, params=True)]
                for r in block.itertuples()]
        md.append(f"## {ds} (paper: {paper_ds})\n" if paper_ds != "–" else f"## {ds} (not a dataset of the paper)\n")
        md.append(markdown_table(header, rows, "lcrrrrrrrrr"))
        if i:
            tex.append(r"\midrule")
        tex += [
            rf" & & & \multicolumn{{3}}{{c}}{{{latex_escape(ours)}}} & \multicolumn{{3}}{{c}}{{{latex_escape(ph)}}} \\",
            r"\cmidrule(lr){4-6} \cmidrule(lr){7-9}",
            r"dataset & method & cont. & L2 (mm) & time (s) & params & L2 (mm) & time (s) & params \\",
            r"\midrule",
        ]
        for r in block.itertuples():
            tex.append(" & ".join(latex_escape(c) for c in (
                r.dataset, paper.METHOD_LABELS.get(r.method, r.method), fmt_number(r.continuous),
                fmt_mean_ci(r.l2_mm, r.l2_mm_ci95), fmt_number(r.time_s), fmt_int(r.params),
                fmt_paper(r.paper_l2_mm), fmt_paper(r.paper_time_s), fmt_paper(r.paper_params, params=True),
            )) + r" \\")
    tex += [r"\bottomrule", r"\end{tabular}", ""]
    missing = df[df["status"] == MISSING]
    if len(missing):
        md.append(f"\n**missing runs:** {', '.join(missing['run_dir'])}\n")
    return [
        write_csv(df, out_dir / "table1.csv"),
        _write_text(out_dir / "table1.md", "\n".join(md)),
        _write_text(out_dir / "table1.tex", "\n".join(tex)),
    ]


# -- super-resolution -------------------------------------------------------------------------
def drawn_points_sentence(df: pd.DataFrame) -> str:
    """Per dataset, the input points the models received (``points_drawn``: the sampler rounds each part's
    share) beside the scaled counts metrics.json records (``points_scaled``); '' without them."""
    if "points_drawn" not in df or df["points_drawn"].isna().all():
        return ""
    parts = []
    for ds, g in df.groupby("dataset", sort=False):
        g = g.drop_duplicates("points").sort_values("points")
        if g["points_drawn"].isna().any():
            continue
        drawn = " / ".join(fmt_int(x) for x in g["points_drawn"])
        scaled = " / ".join(fmt_int(x) if x is not None and not pd.isna(x) else "–" for x in g["points_scaled"])
        parts.append(f"{ds} {drawn} (scaled {scaled})")
    if not parts:
        return ""
    return ("Input points the models received at " + " / ".join(fmt_int(p) for p in sorted(df["points"].unique()))
            + " nominal: " + "; ".join(parts) + " — the sampler gives each part max(4, round(n·|part|/V)) of the "
            "scaled count n (metrics.json `points`), so the total can differ from n by a few points "
            "(CSV: `points_scaled`, `points_drawn`).\n")


def write_super_resolution(df: pd.DataFrame, out_dir: Path) -> list[Path]:
    """super_resolution.csv / .md / .tex: L2 (mm) per dataset × method × input points."""
    out_dir = Path(out_dir)
    label = profile_label(df)
    points = sorted(df["points"].unique())
    md = [
        "# Super-resolution — L2 error (mm) vs number of input points\n",
        f"**{label}.** Models trained with 1,000 input points, evaluated with 500 / 1,000 / 1,500 "
        "(nominal counts for full-size templates; smaller templates scale them by V/5023 (face) or "
        "V/6890 (body)). Mean per-vertex L2 error over the test set in mm ± 95 % CI over test meshes; in brackets "
        "the 95 % t interval over seeds (n/a for one seed). Every test mesh gets its own input subsets "
        "(`eval.sr_repeats` draws per mesh and point count, the same for every method, BCI included); "
        "per-mesh errors are averaged over the draws. † = still improving at its last epoch (not converged). "
        f"**{_count_phrase(df['n_seeds'], 'seed')} per run, {_count_phrase(df['sr_repeats'], 'input subset')} per "
        "test mesh and point count.** Paired differences between methods: `comparisons.md`.\n",
        not_converged_sentence(df),
        drawn_points_sentence(df),
    ]
    header = ["dataset", "method", "decoder params"] + [f"{p} points" for p in points]
    rows, tex_rows = [], []
    for (ds, method), g in df.groupby(["dataset", "method"], sort=False):
        cells = []
        for p in points:
            if not (g["points"] == p).any():
                cells.append(MISSING)
                continue
            r = g[g["points"] == p].iloc[0]
            seeds = fmt_seeds_ci(r["l2_mm_ci95_seeds"], r["n_seeds"])
            cells.append(f"{fmt_mean_ci(r['l2_mm'], r['l2_mm_ci95'])} (seeds: {seeds})")
        conv = g["converged"].iloc[0] if "converged" in g else None
        rows.append([ds, paper.METHOD_LABELS.get(method, method) + dagger(conv), fmt_int(g["decoder_params"].iloc[0])] + cells)
        tex_rows.append(" & ".join(latex_escape(c) for c in [rows[-1][0], rows[-1][1]] + cells) + r" \\")
    md.append(markdown_table(header, rows, "llr" + "r" * len(points)))
    tex = [
        "% Super-resolution — generated by `python -m benchmarks.report`; needs \\usepackage{booktabs}",
        r"\begin{tabular}{ll" + "r" * len(points) + "}",
        r"\toprule",
        rf" & & \multicolumn{{{len(points)}}}{{c}}{{L2 (mm), {latex_escape(label)}}} \\",
        rf"\cmidrule(lr){{3-{2 + len(points)}}}",
        "dataset & method & " + " & ".join(f"{p} points" for p in points) + r" \\",
        r"\midrule",
        *tex_rows,
        r"\bottomrule",
        r"\end{tabular}",
        "",
    ]
    return [
        write_csv(df, out_dir / "super_resolution.csv"),
        _write_text(out_dir / "super_resolution.md", "\n".join(md)),
        _write_text(out_dir / "super_resolution.tex", "\n".join(tex)),
    ]


# -- parameterisation quality -------------------------------------------------------------------
QUALITY_MD_COLUMNS = {  # column → (header, decimals or None for integers / text)
    "dataset": ("dataset", None), "part": ("part", None), "name": ("name", None), "method": ("method", None),
    "vertices": ("vertices", None), "faces": ("faces", None), "fill_vertices": ("fill vertices", None),
    "flips": ("flips", None), "flipped_area_fraction": ("flipped area", 4),
    "angle_error_mean": ("angle err. mean (°)", 3), "angle_error_median": ("median (°)", 3),
    "angle_error_p99": ("p99 (°)", 3), "log_area_std": ("std log area ratio", 3),
    "min_relative_area": ("min rel. area", 4), "min_sphere_edge": ("min sphere edge", 2),
    "centroid_norm": ("centroid norm", 2), "seconds": ("seconds", 2),
}


def write_quality(df: pd.DataFrame, out_dir: Path, label: str = "", sources: Sequence[str] = ()) -> list[Path]:
    """parameterization_quality.csv (every field) / .md (the main ones) — one row per dataset × part;
    ``label``: the profile (and variant) of the runs these maps served, ``sources``: the quality.json files."""
    out_dir = Path(out_dir)
    cols = [c for c in QUALITY_MD_COLUMNS if c in df.columns] or list(df.columns)
    header = [QUALITY_MD_COLUMNS.get(c, (c, None))[0] for c in cols]
    rows = []
    for r in df[cols].itertuples(index=False):
        cells = []
        for c, v in zip(cols, r):
            dec = QUALITY_MD_COLUMNS.get(c, (c, 4))[1]
            if isinstance(v, str):
                cells.append(v)
            elif dec is None:
                cells.append(fmt_int(v) if not isinstance(v, (bool, np.bool_)) else fmt_number(v))
            elif c in ("centroid_norm", "min_sphere_edge") and math.isfinite(_num(v)):
                cells.append(f"{_num(v):.1e}")
            else:
                cells.append(fmt_number(_num(v), dec))
        rows.append(cells)
    md = [
        "# Spherical parameterisation quality (per closed part)\n",
        (f"**{label} profile**; " if label else "")
        + (f"maps from {', '.join(f'`{s}`' for s in sources)}.\n" if sources else ("\n" if label else "")),
        "From each dataset's `quality.json` (SPEC §3.3), measured on the part's original template faces: "
        "flips = faces with det(s_i, s_j, s_k) ≤ 0 and their area fraction; angle error = |mesh corner angle − "
        "chordal sphere-triangle angle| in degrees; std of log(normalised sphere area / normalised mesh area); "
        "smallest relative face area; centroid norm after Möbius centring; method used and seconds. "
        "`fill vertices` were added by hole filling. Every field is in the CSV.\n",
        markdown_table(header, rows, "lrll" + "r" * (len(cols) - 4)),
    ]
    return [write_csv(df, out_dir / "parameterization_quality.csv"),
            _write_text(out_dir / "parameterization_quality.md", "\n".join(md))]


# -- per-part errors -----------------------------------------------------------------------------
def per_part_frame(runs: Iterable[Run], source: str = "pipeline") -> pd.DataFrame:
    """One row per dataset × task × method × part: mean per-vertex L2 (mm) over the part's vertices
    (``l2_mm_by_part``; super-resolution at the training input size), with the run's sphere map
    (``sphere_map`` in metrics.json; runs before the key: auto) and where the run comes from."""
    rows = []
    for r in runs:
        m = r.metrics or {}
        for part, value in (m.get("l2_mm_by_part") or {}).items():
            rows.append({"dataset": r.dataset, "task": r.task, "method": r.method, "part": part,
                         "l2_mm": _num(value), "sphere_map": str(m.get("sphere_map", "auto")),
                         "source": source, "profile": profile_name(r.metrics)})
    return pd.DataFrame(rows, columns=["dataset", "task", "method", "part", "l2_mm", "sphere_map", "source",
                                       "profile"])


def write_per_part(df: pd.DataFrame, out_dir: Path) -> list[Path]:
    """per_part.csv (long form) and per_part.md (per dataset and source: method × part)."""
    out_dir = Path(out_dir)
    md = ["# L2 error (mm) per template part\n",
          f"**{profile_label(df)}.** Mean per-vertex L2 error over the test set and the part's vertices; "
          "super-resolution methods at their training input size (1,000 nominal points). Shows where a "
          "whole-mesh error comes from (e.g. the limbs, whose sphere maps are the most distorted: see "
          "`parameterization_quality.md`). `sphere map`: the template's sphere map (`sphere_map`: auto = "
          "the paper's conformal map, balanced = area-corrected, `data_pipelines/balanced.py`).\n"]
    for (ds, source), g in df.groupby(["dataset", "source"], sort=False):
        parts = list(dict.fromkeys(g["part"]))
        header = ["task", "method", "sphere map", *parts]
        rows = []
        for (task, method, smap), h in g.groupby(["task", "method", "sphere_map"], sort=False):
            vals = dict(zip(h["part"], h["l2_mm"]))
            rows.append([task, paper.METHOD_LABELS.get(method, method), smap,
                         *(fmt_number(vals.get(p)) for p in parts)])
        title = ds if source == "pipeline" else f"{ds}: {source}"
        md += [f"## {title}\n", markdown_table(header, rows, "lll" + "r" * len(parts)), ""]
    df = df.assign(l2_mm=pd.to_numeric(df["l2_mm"], errors="coerce")) if "l2_mm" in df else df   # object after an empty concat
    return [write_csv(df, out_dir / "per_part.csv"), _write_text(out_dir / "per_part.md", "\n".join(md))]


# -- parameter budgets ---------------------------------------------------------------------------
PARAMS_COLUMNS = ["dataset", "method", "decoder_params", "total_params", "target", "deviation_pct",
                  "within_tolerance", "count", "continuous", "widths"]


def params_frame(counts: Mapping[str, Sequence[Mapping[str, Any]]]) -> pd.DataFrame:
    """One row per dataset × method from each dataset's ``benchmarks.params`` JSON list."""
    rows = []
    for ds, items in counts.items():
        for it in items:
            counted = it.get("decoder_params") if it.get("count", "decoder") == "decoder" else it.get("total_params")
            target = it.get("target")
            rows.append({
                "dataset": ds, "method": it.get("method"),
                "decoder_params": it.get("decoder_params"), "total_params": it.get("total_params"),
                "target": target,
                "deviation_pct": 100.0 * (counted - target) / target if target and counted is not None else math.nan,
                "within_tolerance": it.get("within_tolerance"), "count": it.get("count", ""),
                "continuous": it.get("continuous"),
                "widths": "; ".join(f"{k}={v}" for k, v in (it.get("widths") or {}).items()),
            })
    return pd.DataFrame(rows, columns=PARAMS_COLUMNS)


def write_params_table(df: pd.DataFrame, out_dir: Path, profile: str = "") -> list[Path]:
    """params.csv / params.md: decoder and total parameter counts against the budget (SPEC §4.8)."""
    out_dir = Path(out_dir)
    header = ["dataset", "method", "decoder params", "total params", "budget target", "Δ %", "within ±1 %",
              "arbitrary res.", "widths"]
    rows = [[r.dataset, paper.METHOD_LABELS.get(r.method, r.method), fmt_int(r.decoder_params), fmt_int(r.total_params),
             fmt_int(r.target) if r.target is not None and math.isfinite(_num(r.target)) else "–",
             f"{r.deviation_pct:+.2f}" if math.isfinite(_num(r.deviation_pct)) else "–",
             fmt_number(r.within_tolerance) if r.within_tolerance is not None and r.within_tolerance is not pd.NA
             and not (isinstance(r.within_tolerance, float) and math.isnan(r.within_tolerance)) else "–",
             fmt_number(bool(r.continuous)) if r.continuous is not None else "–", r.widths]
            for r in df.itertuples()]
    md = [
        "# Parameter counts and budgets (SPEC §4.8)\n",
        f"{profile + ' profile. ' if profile else ''}Budget targets are the paper's Table I counts "
        "(face 378K, body 547K; decoder only, as the reference code counts them) times the profile's "
        "`params.budget_scale`; the budget solver picks each decoder's free widths. The shared encoder is "
        "excluded from `decoder params` and included in `total params`.\n",
        markdown_table(header, rows, "llrrrrccl"),
    ]
    return [write_csv(df, out_dir / "params.csv"), _write_text(out_dir / "params.md", "\n".join(md))]


# -- sweeps ---------------------------------------------------------------------------------------
SWEEP_METRICS = ("l2_mm_mean", "l2_mm_median", "l2_mm_std", "dense_l2_mm", "test_set_inference_s",
                 "decoder_params", "total_params")


def parse_override(text: str) -> tuple[str, Any] | None:
    """'method.fourier_scale=6.28' → ('method.fourier_scale', 6.28); deletions/hydra.* → None."""
    import yaml

    text = text.strip()
    if "=" not in text or text.startswith("~"):
        return None
    key, value = text.split("=", 1)
    key = key.lstrip("+")
    if key.startswith("hydra.") or key == "hydra":
        return None
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError:
        parsed = value
    if isinstance(parsed, (list, dict)):
        parsed = value
    return key, parsed


def _flat_config(d: Mapping[str, Any], prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flat_config(v, f"{key}."))
        else:
            out[key] = v if not isinstance(v, list) else str(v)
    return out


def sweep_job_dirs(sweep_dir: Path) -> list[Path]:
    """Job folders of a sweep: sub-folders holding metrics.json, .hydra/ or the job's outcome file
    (``job_outcome.json``, benchmarks/sweep_guard.py; numeric names first). A folder that is itself
    a job (it has ``.hydra/`` or an outcome file) is not a sweep: its ``dvclive/`` (which holds a
    metrics.json too), ``checkpoints/`` and seed folders are not jobs; hidden folders never are."""
    from benchmarks.sweep_guard import OUTCOME_FILE

    sweep_dir = Path(sweep_dir)
    if (sweep_dir / ".hydra").is_dir() or (sweep_dir / OUTCOME_FILE).is_file():
        return []
    jobs = [p for p in sweep_dir.iterdir()
            if p.is_dir() and not p.name.startswith(".") and p.name not in ("dvclive", "checkpoints")
            and ((p / "metrics.json").is_file() or (p / ".hydra").is_dir() or (p / OUTCOME_FILE).is_file())]
    return sorted(jobs, key=lambda p: (not p.name.isdigit(), int(p.name) if p.name.isdigit() else 0, p.name))


def sweep_frame(sweep_dir: Path) -> tuple[pd.DataFrame, list[str]]:
    """Aggregate a sweep folder → (one row per job, the swept keys).

    Swept keys come from each job's ``.hydra/overrides.yaml`` (keys whose values differ between
    jobs; ``hydra.*`` overrides are ignored); without overrides files, from the leaves of
    ``.hydra/config.yaml`` that differ between jobs (a job that failed before Hydra's files were
    written: from its outcome file). Every job is kept, its ``status`` from ``sweep_job_status``
    (ok | failed | incomplete | missing) and a failed job's reason in ``error``.
    """
    import json

    import yaml

    from benchmarks.sweep_guard import read_outcome

    sweep_dir = Path(sweep_dir)
    records, keyed = [], []
    for job in sweep_job_dirs(sweep_dir):
        hydra_dir = job / ".hydra"
        params: dict[str, Any] = {}
        outcome = read_outcome(job)
        if (hydra_dir / "overrides.yaml").is_file() or (outcome and not hydra_dir.is_dir()):
            lines = (yaml.safe_load((hydra_dir / "overrides.yaml").read_text()) if (hydra_dir / "overrides.yaml").is_file()
                     else outcome.get("overrides"))
            for line in lines or []:
                kv = parse_override(str(line))
                if kv:
                    params[kv[0]] = kv[1]
            keyed.append("overrides")
        elif (hydra_dir / "config.yaml").is_file():
            params = _flat_config(yaml.safe_load((hydra_dir / "config.yaml").read_text()) or {})
            keyed.append("config")
        metrics_path = job / "metrics.json"
        metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else None
        records.append((job, params, metrics))
    all_keys = sorted({k for _, p, _ in records for k in p})
    swept = [k for k in all_keys if len({repr(p.get(k)) for _, p, _ in records}) > 1]
    keep = all_keys if keyed and all(k == "overrides" for k in keyed) else swept
    rows = []
    for job, params, metrics in records:
        row = {"sweep": sweep_dir.name, "job": job.name}
        row.update({k: params.get(k) for k in keep})
        status, error = sweep_job_status(job, metrics)
        row.update(sweep_metric_columns(metrics if status == "ok" else None, status))
        row["error"] = error
        rows.append(row)
    return _sweep_df(rows), swept


def sweep_job_status(job: Path, metrics: Mapping[str, Any] | None) -> tuple[str, str | None]:
    """A sweep job's status and, when it failed, why (the first line of its error).

    ``ok``: metrics.json (unless run.json says the run failed after it: then it is a stale one);
    ``failed``: the job's outcome file (benchmarks/sweep_guard.py: the job raised, even before its
    run.json existed) or its run.json (a seeds job: a seed's) says so; ``incomplete``: run.json says
    running — killed, or still training — and there are no metrics; ``missing``: none of these
    (e.g. killed before its run.json was written). A finished run whose rerun failed stays ``ok``
    (its metrics hold, as its run.json says)."""
    import json

    from benchmarks.sweep_guard import read_outcome

    def read(path: Path) -> dict:
        try:
            rec = json.loads(path.read_text())
        except (OSError, ValueError):
            return {}
        return rec if isinstance(rec, dict) else {}

    job = Path(job)
    own = read(job / "run.json") if (job / "run.json").is_file() else None
    runs = [own] if own is not None else [read(p) for p in sorted(job.glob("seed*/run.json"))]
    if metrics is not None and (own or {}).get("status") != "failed":
        return "ok", None
    outcome = read_outcome(job) or {}
    if outcome.get("status") == "failed":
        return "failed", outcome.get("error") or None
    for run in runs:
        if run.get("status") == "failed":
            return "failed", run.get("error") or None
    if any(run.get("status") == "running" for run in runs):
        return "incomplete", None
    return MISSING, None


def sweep_metric_columns(metrics: Mapping[str, Any] | None, status: str | None = None) -> dict[str, Any]:
    """The metric columns of one sweep row (``status`` defaults to ok / missing)."""
    m = metrics or {}
    row: dict[str, Any] = {key: _num(m.get(key)) for key in SWEEP_METRICS}
    for p in SR_POINTS:
        if p in (m.get("l2_mm_by_points") or {}):
            row[f"l2_mm_{p}_points"] = sr_point_value(m, p)[0]
    row["l2_mm_ci95"] = ci95(m.get("l2_mm_per_mesh"))
    row["l2_mm_ci95_seeds"] = seeds_ci(m)      # a multi-seed job (seeds=[…]): the t interval over its seeds
    row["n_seeds"] = n_seeds(m)
    row["profile"] = profile_name(m)
    row["status"] = status or ("ok" if metrics is not None else MISSING)
    return row


def _sweep_df(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame(rows)
    if len(df):
        df = df.dropna(axis=1, how="all")
        last = ("profile", "status", "error")
        df = df[[c for c in df.columns if c not in last] + [c for c in last if c in df]]
    return df


@dataclass(frozen=True)
class Experiment:
    """One DVC experiment of a queued sweep: its name, commit, state, flat params and runs."""
    name: str
    rev: str
    status: str                                   # ok | failed | queued | running | …
    params: Mapping[str, Any]                     # flat params.yaml ("train.lr" → 0.001)
    runs: Mapping[str, Mapping[str, Any] | None]  # "reconstruction/synth_face/sis" → metrics.json


def dvc_sweep_frame(name: str, experiments: Sequence[Experiment]) -> tuple[pd.DataFrame, list[str]]:
    """Aggregate a DVC experiment sweep → (one row per experiment × pipeline run, the swept keys).

    Swept keys are the params.yaml leaves whose values differ between the experiments; the
    pseudo-key ``run`` (task/dataset/method) tells the pipeline's runs apart. Runs whose
    metrics.json is the same in every finished experiment were not rerun by the sweep (stages
    outside ``dvc exp run``'s targets) and are left out. An experiment that has not finished
    keeps one row with its state in ``status``.
    """
    import json

    all_keys = sorted({k for e in experiments for k in e.params})
    swept = [k for k in all_keys if len({repr(e.params.get(k)) for e in experiments}) > 1]
    done = [e for e in experiments if e.status == "ok"]
    run_names = sorted({r for e in done for r in e.runs})
    if len(done) > 1:
        run_names = [r for r in run_names
                     if len({json.dumps(e.runs.get(r), sort_keys=True) for e in done}) > 1]
    rows = []
    for e in experiments:
        base = {"sweep": name, "job": e.name, "rev": e.rev[:7], **{k: e.params.get(k) for k in swept}}
        if e.status != "ok" or not run_names:
            rows.append({**base, "run": None, **sweep_metric_columns(None, e.status if e.status != "ok" else MISSING)})
            continue
        for run in run_names:
            rows.append({**base, "run": run, **sweep_metric_columns(e.runs.get(run))})
    return _sweep_df(rows), swept
