"""The converged study's side-by-side summary (issue 11): ``results/study/summary.md``.

    python -m benchmarks.studies.summary [--study results/study]

Reads what the report stage wrote for each variant (``<study>/<variant>/tables/table1.csv``,
``super_resolution.csv``, ``comparisons.csv``, ``claims.csv``; variants that have not run yet are
left out) and writes one page: Table I's ranking per dataset beside the paper's, the fusion
ablation with ``fusion`` = paper / mixer / none side by side (paired verdicts from the comparisons
table), every claim's verdict per variant, and how many runs converged. Generated; the findings in
words live in ``<study>/README.md``.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import pandas as pd

from benchmarks import paper
from data_pipelines.errors import UserError, report_user_errors
from data_pipelines.mesh_io import atomic_path

VARIANTS = ("paper", "reference")
FUSION = {("paper", "sis_local"): "paper (Eq. 6)", ("reference", "sis_local"): "mixer (code)",
          ("paper", "sis_wo_fusion"): "none (SIS w/o)", ("reference", "sis_wo_fusion"): "none (code layout)",
          # BCI is not trained, but it interpolates within parts: the reference body's 10 parts give
          # it other numbers than the paper's 6 (on the face both variants agree to 1e-8)
          ("paper", "bci"): "BCI (paper variant)", ("reference", "bci"): "BCI (reference variant)"}


def _read(path: Path) -> pd.DataFrame | None:
    return pd.read_csv(path) if path.is_file() else None


def _fmt(x, ci=None, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    s = f"{x:.{digits}g}" if abs(x) < 10 else f"{x:.1f}"
    if ci is not None and not (isinstance(ci, float) and math.isnan(ci)):
        s += f" ± {ci:.2g}"
    return s


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "|".join([":---"] * len(header)) + "|",
            *["| " + " | ".join(map(str, r)) + " |" for r in rows]]


def _converged(x) -> bool:
    return x is True or str(x) == "True"


def paper_ranks(dataset: str) -> dict[str, int]:
    """The paper's Table I rank (1 = lowest L2) of every method it reports on ``dataset``'s real counterpart."""
    rows = sorted((r for r in paper.TABLE1 if r.dataset == paper.PAPER_DATASET.get(dataset, dataset)),
                  key=lambda r: r.l2_mm)
    return {r.method: i + 1 for i, r in enumerate(rows)}


def ranking(t1: pd.DataFrame) -> list[str]:
    """Table I: our mean L2 (± 95 % CI over seeds), rank, converged; the paper's L2 and its rank in the
    paper's whole Table I (not among the methods that ran here). Our order is compared with the paper's
    only when at least two of its methods ran."""
    out = []
    for ds, g in t1.groupby("dataset", sort=True):
        g = g.sort_values("l2_mm").reset_index(drop=True)
        ours = {m: i + 1 for i, m in enumerate(g["method"])}
        theirs = paper_ranks(ds)
        rows = [[paper.METHOD_LABELS.get(r["method"], r["method"]), _fmt(r["l2_mm"], r.get("l2_mm_ci95_seeds")),
                 ours[r["method"]], _fmt(r["paper_l2_mm"]), theirs.get(r["method"], "–"),
                 "yes" if _converged(r["converged"]) else "no"] for _, r in g.iterrows()]
        same = [m for m in ours if m in theirs]
        real = paper.PAPER_DATASET.get(ds, ds)
        if len(same) < 2:
            names = ", ".join(paper.METHOD_LABELS.get(m, m) for m in same) or "none of Table I's methods"
            verdict = f"only {names} ran in this variant: no ranking to compare with the paper's on {real}."
        else:
            agree = sorted(same, key=ours.get) == sorted(same, key=theirs.get)
            verdict = f"our ranking {'matches' if agree else 'differs from'} the paper's on {real}."
        out += [f"**{ds}** — {verdict}", ""]
        out += _table(["method", "L2 mm (± 95 % CI over seeds)", "rank", "paper L2 mm", "paper rank (Table I)",
                       "converged"], rows)
        out.append("")
    return out


def fusion_table(sr: dict[str, pd.DataFrame], comp: dict[str, pd.DataFrame]) -> list[str]:
    """SR L2 per dataset × points for every fusion, and the paired fusion-vs-none verdict per variant."""
    frames = []
    for v, df in sr.items():
        d = df.copy()
        d["column"] = [FUSION.get((v, m)) for m in d["method"]]
        frames.append(d.dropna(subset=["column"]))
    if not frames:
        return ["(no super-resolution results yet)", ""]
    df = pd.concat(frames, ignore_index=True)
    cols = [c for c in FUSION.values() if c in set(df["column"])]
    verdicts = {}
    for v, c in comp.items():
        sel = c[(c["task"] == "super_resolution") & (c["a"] == "sis_local") & (c["b"] == "sis_wo_fusion")]
        for r in sel.itertuples(index=False):
            verdicts[(v, r.dataset, int(r.points))] = f"{r.verdict} ({r.mean_diff:+.3g} mm [{r.ci_low:+.3g}, {r.ci_high:+.3g}])"
    rows = []
    for (ds, pts), g in df.groupby(["dataset", "points"], sort=True):
        vals = {r.column: _fmt(r.l2_mm, r.get("l2_mm_ci95_seeds")) for _, r in g.iterrows()}
        rows.append([ds, int(pts), *[vals.get(c, "–") for c in cols],
                     *[verdicts.get((v, ds, int(pts)), "–") for v in sr]])
    head = ["dataset", "points", *[f"{c} L2 mm" for c in cols], *[f"{v}: fused − none" for v in sr]]
    return _table(head, rows) + [""]


def claims_table(claims: dict[str, pd.DataFrame]) -> list[str]:
    if not claims:
        return ["(no claims yet)", ""]
    ids = sorted({c for df in claims.values() for c in df["claim"]})
    first = next(iter(claims.values())).set_index("claim")
    rows = []
    for cid in ids:
        stmt = first["statement"].get(cid, "") if cid in first.index else ""
        rows.append([cid, stmt, *[(df.set_index("claim")["verdict"].get(cid, "–")) for df in claims.values()]])
    return _table(["claim", "statement", *[f"{v} variant" for v in claims]], rows) + [""]


def convergence(frames: dict[str, list[pd.DataFrame]]) -> list[str]:
    out = []
    for v, dfs in frames.items():
        cols = ["dataset", "method", "converged"] + (["status"] if all("status" in d for d in dfs if d is not None) else [])
        rows = pd.concat([d[cols] for d in dfs if d is not None], ignore_index=True)
        rows = rows[rows["method"] != "bci"].drop_duplicates(["dataset", "method"])   # BCI is not trained
        ran = rows["status"].fillna("").astype(str).ne("missing") if "status" in rows else pd.Series(True, rows.index)
        ok = rows["converged"].map(_converged)
        improving = rows.loc[ran & ~ok, ["dataset", "method"]].itertuples(index=False)
        missing = rows.loc[~ran, ["dataset", "method"]].itertuples(index=False)
        text = [", ".join(f"{m}/{d}" for d, m in improving), ", ".join(f"{m}/{d}" for d, m in missing)]
        out.append(f"- {v} variant: {int((ok & ran).sum())} of {int(ran.sum())} trained runs converged (all seeds)"
                   + (f": still improving — {text[0]}" if text[0] else "")
                   + (f"; not run yet — {text[1]}" if text[1] else ""))
    return out + [""]


def write_summary(study: Path) -> Path:
    study = Path(study)
    found = [v for v in VARIANTS if (study / v / "tables" / "table1.csv").is_file()
             or (study / v / "tables" / "super_resolution.csv").is_file()]
    if not found:
        raise UserError(f"{study}: no variant has tables yet (run `make study` or "
                        "`sh benchmarks/studies/study.sh paper <dataset>`)")
    t1 = {v: _read(study / v / "tables" / "table1.csv") for v in found}
    sr = {v: d for v in found if (d := _read(study / v / "tables" / "super_resolution.csv")) is not None}
    comp = {v: d for v in found if (d := _read(study / v / "tables" / "comparisons.csv")) is not None}
    claims = {v: d for v in found if (d := _read(study / v / "claims.csv")) is not None}
    lines = ["# The converged study — side by side", "",
             "Generated by `python -m benchmarks.studies.summary` from `results/study/<variant>/`; do not edit. "
             "Study profile (conf/profile/study.yaml), procedural data; the findings in words: README.md.", ""]
    for v in found:
        if t1[v] is not None:
            lines += [f"## Table I ranking, {v} variant", "", *ranking(t1[v])]
    lines += ["## Fusion ablation: fusion = paper, mixer and none", "",
              "Super-resolution L2 (mm, mean over seeds ± 95 % CI over seeds). The paired columns: SIS local − "
              "SIS w/o of the same variant (paired bootstrap over test meshes, nested over seeds).", "",
              *fusion_table(sr, comp)]
    lines += ["## Claims of the paper, per variant", "", *claims_table(claims)]
    lines += ["## Convergence", "", *convergence({v: [t1.get(v), sr.get(v)] for v in found})]
    out = study / "summary.md"
    with atomic_path(out) as tmp:
        tmp.write_text("\n".join(lines), encoding="utf-8")
    return out


@report_user_errors
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.studies.summary", description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=Path, default=Path("results/study"))
    print(write_summary(ap.parse_args(argv).study))
    return 0


if __name__ == "__main__":
    sys.exit(main())
