"""The paper's claims (§IV), each with a verdict read off the paired comparisons (issue 10, item 5).

``claims_frame(comparisons)`` turns rows of ``benchmarks.comparisons.comparisons_frame`` into one
row per claim C1…C7: the paper's evidence, ours (paired differences with their CI, profile,
seeds, convergence) and a verdict:

* ``reproduced`` — every comparison the claim needs says what the paper says;
* ``contradicted`` — at least one says the opposite, significantly;
* ``inconclusive: <why>`` — a comparison is not significant, a run is missing, there are fewer
  than ``compare.min_seeds`` seeds (``single seed``), or a run the claim rests on had not
  converged (``not converged``; timing claims do not depend on convergence). What the statistics
  alone would say is kept in the ``statistics`` column.

"On par" (C3): the paired difference is not significant and within ``±compare.on_par_rel`` of
the pair's mean L2 (default 5 %); significantly outside the band = contradicted.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import pandas as pd

from benchmarks import paper
from benchmarks.comparisons import A_BETTER, B_BETTER, NO_DIFF, RECONSTRUCTION, SR_POINTS, SUPER_RESOLUTION, CompareConfig

REPRODUCED, CONTRADICTED = "reproduced", "contradicted"
# a claim names the paper's datasets; our datasets answer for them by paper.paper_dataset (the procedural
# stand-ins synth_face / synth_body, or the real loaders coma / dfaust: whichever the comparisons hold)
FACE, BODY = "COMA", "DFAUST"
DATASETS = (FACE, BODY)
STAND_IN = {v: k for k, v in paper.PAPER_DATASET.items()}    # named in "missing" when neither is there
COLUMNS = ["claim", "verdict", "statistics", "profile", "seeds", "converged", "evidence", "paper", "statement"]


@dataclass(frozen=True)
class Claim:
    key: str
    statement: str
    paper: str
    task: str
    metric: str
    a: str
    bs: tuple[str, ...]
    datasets: tuple[str, ...]
    expect: str            # A_BETTER | B_BETTER | "on par"
    points: tuple[str, ...] = ()


def _paper_l2(ds: str, *methods: str) -> str:
    return " vs ".join(f"{paper.paper_row(ds, m).l2_mm:g}" for m in methods)


def _paper_time(ds: str) -> str:
    return ", ".join(f"{paper.METHOD_LABELS[m]} {paper.paper_row(ds, m).time_s:g} s" for m in paper.TABLE1_METHODS)


CLAIMS: tuple[Claim, ...] = (
    Claim("C1", "reconstruction: SIS has lower L2 than TDeform on both datasets",
          f"Table I: COMA {_paper_l2('COMA', 'sis', 'tdeform')}, DFAUST {_paper_l2('DFAUST', 'sis', 'tdeform')} mm (SIS vs TDeform)",
          RECONSTRUCTION, "l2_mm", "sis", ("tdeform",), DATASETS, A_BETTER),
    Claim("C2", "reconstruction: on the face dataset SIS has lower L2 than FeaStNet",
          f"Table I: COMA {_paper_l2('COMA', 'sis', 'feastnet')} mm (SIS vs FeaStNet)",
          RECONSTRUCTION, "l2_mm", "sis", ("feastnet",), (FACE,), A_BETTER),
    Claim("C3", "reconstruction: on the face dataset SIS is on par with LSA-small",
          f"Table I: COMA {_paper_l2('COMA', 'sis', 'lsa_small')} mm (SIS vs LSA-small)",
          RECONSTRUCTION, "l2_mm", "sis", ("lsa_small",), (FACE,), "on par"),
    Claim("C4", "reconstruction: on the body dataset SIS is worse than LSA-small and FeaStNet",
          f"Table I: DFAUST {_paper_l2('DFAUST', 'sis', 'lsa_small', 'feastnet')} mm (SIS vs LSA-small / FeaStNet)",
          RECONSTRUCTION, "l2_mm", "sis", ("lsa_small", "feastnet"), (BODY,), B_BETTER),
    Claim("C5", "timing: SIS infers the test set fastest of the four",
          f"Table I (RTX 2080Ti): COMA {_paper_time('COMA')}; DFAUST {_paper_time('DFAUST')}",
          RECONSTRUCTION, "time_s", "sis", ("lsa_small", "feastnet", "tdeform"), DATASETS, A_BETTER),
    Claim("C6", "super-resolution: SIS local beats BCI at 500, 1,000 and 1,500 input points, both datasets",
          "paper §IV, super-resolution figure: SIS's L2 below barycentric interpolation at every input size on COMA and DFAUST",
          SUPER_RESOLUTION, "l2_mm", "sis_local", ("bci",), DATASETS, A_BETTER, SR_POINTS),
    Claim("C7", "ablation: fusion beats SIS w/o at every point count, both datasets",
          "paper §IV, ablation figure: SIS (with feature fusion) below SIS_w/o at every input size on COMA and DFAUST "
          "(fusion removed, widths kept)",
          SUPER_RESOLUTION, "l2_mm", "sis_local", ("sis_wo_fusion",), DATASETS, A_BETTER, SR_POINTS),
)


def _row_text(r) -> str:
    unit = "mm" if r.metric == "l2_mm" else "s"
    pts = f" @ {r.points} pts" if r.points not in ("", None) and not _nan(r.points) else ""
    lab = paper.METHOD_LABELS
    ci = f"[{r.ci_low:+.3g}, {r.ci_high:+.3g}]" if math.isfinite(r.ci_low) else "[n/a]"
    return (f"{r.dataset}{pts}: {lab.get(r.a, r.a)} − {lab.get(r.b, r.b)} = {r.mean_diff:+.3g} {unit} {ci} "
            f"({r.verdict}; {r.a_mean:.3g} vs {r.b_mean:.3g}{', %+.1f %%' % (100 * r.rel_diff) if r.metric == 'l2_mm' else ''})")


def _nan(x) -> bool:
    try:
        return math.isnan(float(x))
    except (TypeError, ValueError):
        return False


def _statistics(claim: Claim, rows: pd.DataFrame, cfg: CompareConfig) -> str:
    """What the comparisons alone say about ``claim`` (no seed / convergence gate)."""
    unpaired = rows["verdict"].astype(str).str.startswith("n/a")
    if unpaired.any():
        return (f"inconclusive: {int(unpaired.sum())} of {len(rows)} comparisons without a verdict "
                f"({rows['verdict'][unpaired].iloc[0][len('n/a: '):]})")
    if claim.expect == "on par":
        on_par = (rows["verdict"] == NO_DIFF) & (rows["rel_diff"].abs() <= cfg.on_par_rel)
        off = (rows["verdict"] != NO_DIFF) & (rows["rel_diff"].abs() > cfg.on_par_rel)
        if on_par.all():
            return REPRODUCED
        if off.any():
            return CONTRADICTED
        return (f"inconclusive: difference not significant but outside ±{100 * cfg.on_par_rel:g} %"
                if (rows["verdict"] == NO_DIFF).any() else
                f"inconclusive: significant but within ±{100 * cfg.on_par_rel:g} %")
    opposite = B_BETTER if claim.expect == A_BETTER else A_BETTER
    if (rows["verdict"] == claim.expect).all():
        return REPRODUCED
    if (rows["verdict"] == opposite).any():
        return CONTRADICTED
    n = int((rows["verdict"] != claim.expect).sum())
    return f"inconclusive: no significant difference in {n} of {len(rows)} comparisons"


def claims_frame(comparisons: pd.DataFrame, cfg: CompareConfig = CompareConfig(),
                 claims: Sequence[Claim] = CLAIMS) -> pd.DataFrame:
    """One row per claim (see the module docstring and ``COLUMNS``)."""
    out = []
    paper_of = {d: paper.paper_dataset(str(d)) for d in comparisons["dataset"].unique()}
    for c in claims:
        ours = [d for d, pds in paper_of.items() if pds in c.datasets]
        sel = comparisons[(comparisons["task"] == c.task) & (comparisons["metric"] == c.metric)
                          & (comparisons["a"] == c.a) & comparisons["b"].isin(c.bs)
                          & comparisons["dataset"].isin(ours)]
        answering = [d for pds in c.datasets for d in ([d for d in ours if paper_of[d] == pds] or [STAND_IN[pds]])]
        needed = [(ds, b, p) for ds in answering for b in c.bs for p in (c.points or ("",))]
        have = {(r.dataset, r.b, str(r.points)) for r in sel.itertuples()}
        missing = [f"{ds}/{b}{'@' + p if p else ''}" for ds, b, p in needed if (ds, b, p) not in have]
        profiles = sorted({p for p in sel["profile"] if p})
        # rows of runs trained with different seeds have no seed count of their own: their statistics say so
        paired = sel[~sel["verdict"].astype(str).str.startswith("n/a: seeds differ")]
        seeds = sorted({int(n) for n in paired["n_seeds"]})
        runs_conv = {}
        for r in sel.itertuples():
            runs_conv[(r.dataset, r.a)] = r.a_converged
            runs_conv[(r.dataset, r.b)] = r.b_converged
        # BCI has nothing to train (converged = None): only trained runs must have converged
        not_conv = sorted(f"{m}/{ds}" for (ds, m), v in runs_conv.items() if v is False)
        undecided = sorted(f"{m}/{ds}" for (ds, m), v in runs_conv.items() if v is None and m != "bci")
        stats = _statistics(c, sel, cfg) if len(sel) else "inconclusive: no runs"
        reasons = []
        if missing:
            reasons.append(f"missing comparisons ({', '.join(missing)})")
        if seeds and min(seeds) < cfg.min_seeds:
            reasons.append("single seed" if min(seeds) == 1 else f"{min(seeds)} seeds (< {cfg.min_seeds})")
        if c.metric != "time_s" and (not_conv or undecided):
            reasons.append("not converged (" + ", ".join(not_conv + [f"{u}: unknown" for u in undecided]) + ")")
        if not reasons:
            final = stats
        elif stats.startswith("inconclusive"):
            final = f"inconclusive: {', '.join(reasons)}; {stats[len('inconclusive: '):]}"
        else:
            final = f"inconclusive: {', '.join(reasons)}"
        conv = ("n/a (timing)" if c.metric == "time_s" else "n/a (no runs)" if not len(sel) else
                "yes" if not not_conv and not undecided else "no: " + ", ".join(not_conv + undecided))
        out.append({
            "claim": c.key, "verdict": final, "statistics": stats,
            "profile": ", ".join(profiles), "seeds": ", ".join(map(str, seeds)),
            "converged": conv,
            "evidence": "; ".join(_row_text(r) for r in sel.itertuples()) or "no runs",
            "paper": c.paper, "statement": c.statement,
        })
    return pd.DataFrame(out, columns=COLUMNS)


def data_sentence(datasets: Sequence[str]) -> str:
    """What our data are, for the claims' header: procedural stand-ins, the real datasets, or both."""
    procedural = [d for d in datasets if d in paper.PAPER_DATASET]
    real = [d for d in datasets if d in paper.REAL_DATASET]
    parts = []
    if procedural:
        parts.append("procedural stand-ins (" + ", ".join(f"{d} ↔ {paper.PAPER_DATASET[d]}" for d in procedural)
                     + "; the paper's evidence is on the real datasets)")
    if real:
        parts.append("the paper's datasets themselves (" + ", ".join(f"{d} = {paper.REAL_DATASET[d]}" for d in real)
                     + ", with our split, profile and hardware)")
    return ("Our data: " + " and ".join(parts) + ".") if parts else "No dataset of the paper among the runs."


def write_claims(df: pd.DataFrame, out_root: Path, cfg: CompareConfig = CompareConfig(),
                 datasets: Sequence[str] = ("synth_face", "synth_body")) -> list[Path]:
    """results/claims.csv and results/claims.md (generated from the comparisons table, never by hand)."""
    from benchmarks.tables import _write_text, markdown_table, write_csv

    out_root = Path(out_root)
    md = [
        "# Claims of the paper — verdicts from our paired comparisons\n",
        "Generated by `python -m benchmarks.report` from `tables/comparisons.csv`; do not edit. A claim is "
        f"`reproduced` when every comparison it rests on agrees with the paper at {int(cfg.level * 100)} % "
        "(paired bootstrap over test meshes, nested over seeds), `contradicted` when one disagrees "
        f"significantly, and `inconclusive: <why>` otherwise — also when there are fewer than {cfg.min_seeds} "
        "seeds (`single seed`) or a run it rests on was still improving (`not converged`). The `statistics` "
        "column says what the comparisons alone show. \"On par\" = not significant and within "
        f"±{100 * cfg.on_par_rel:g} % of the pair's mean L2. {data_sentence(datasets)}\n",
    ]
    rows = [[r.claim, r.statement, r.verdict, r.statistics, r.profile, r.seeds, r.converged, r.evidence, r.paper]
            for r in df.itertuples()]
    md.append(markdown_table(["claim", "statement", "verdict", "statistics", "profile", "seeds", "converged",
                              "our evidence (A − B, 95 % CI)", "paper"], rows, "lllllllll"))
    return [write_csv(df, out_root / "claims.csv"), _write_text(out_root / "claims.md", "\n".join(md))]
