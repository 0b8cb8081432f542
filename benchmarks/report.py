"""Regenerate results/ (tables, plots, README) from the runs' metrics.json.

    python -m benchmarks.report --runs runs --out results --data data --size small
    python -m benchmarks.report --no-runs --sweeps multirun --out results     # Hydra sweeps only
    python -m benchmarks.report --no-runs --dvc-sweep lr --out results        # DVC queued sweep "lr"

Runs live at ``<runs>/<task>/<dataset>/<method>/`` (``metrics.json``, optional
``qualitative.npz``); the expected set is ``benchmarks/stages/matrix.yaml``. By default a missing
run is an error that names every missing run folder (what the DVC pipeline wants);
``--allow-missing`` writes partial tables whose missing rows say ``missing``.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import yaml

from benchmarks import plots, tables
from benchmarks.tables import Run
from data_pipelines.errors import UserError, report_user_errors
from data_pipelines.mesh_io import atomic_path

MATRIX_FILE = Path(__file__).resolve().parent / "stages" / "matrix.yaml"
RECONSTRUCTION, SUPER_RESOLUTION = "reconstruction", "super_resolution"
REQUIRED = {
    RECONSTRUCTION: ("l2_mm_mean", "l2_mm_per_mesh", "decoder_params", "continuous", "test_set_inference_s"),
    SUPER_RESOLUTION: ("l2_mm_by_points",),
}
QUALITATIVE_METHODS = ("sis_local", "bci")
OPTIONAL_SR_METHODS = ("sis_wo_fusion_matched",)   # budget-matched ablation: reported when its run exists
COMPARE_CONFIG = Path(__file__).resolve().parents[1] / "conf" / "report.yaml"


def load_compare_config(path: Path = COMPARE_CONFIG):
    """The ``compare`` node of conf/report.yaml (bootstrap, CI level, "on par" band, seeds a claim needs)."""
    from benchmarks.comparisons import CompareConfig

    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: not found (the report's comparison settings)")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict) or not isinstance(data.get("compare", {}), dict):
        raise UserError(f"{path}: expected a mapping with a 'compare' mapping")
    return CompareConfig.from_mapping(data.get("compare"), f"{path}: compare")


def load_matrix(path: Path = MATRIX_FILE) -> dict[str, Any]:
    """The experiment matrix (datasets, methods per task) shared with dvc.yaml."""
    return yaml.safe_load(Path(path).read_text())["matrix"]


def run_dir(runs_root: Path, task: str, dataset: str, method: str) -> Path:
    return Path(runs_root) / task / dataset / method


def load_metrics(path: Path, task: str) -> dict:
    """Parse a run's metrics.json and check the fields the report reads (UserError names them)."""
    try:
        metrics = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(metrics, dict):
        raise UserError(f"{path}: expected a JSON object")
    absent = [k for k in REQUIRED[task] if k not in metrics]
    if absent:
        raise UserError(f"{path}: missing field(s) {', '.join(absent)}")
    if task == SUPER_RESOLUTION:
        byp = metrics["l2_mm_by_points"]
        if not isinstance(byp, dict) or not set(tables.SR_POINTS) <= set(byp):
            raise UserError(f"{path}: field 'l2_mm_by_points' must have keys {', '.join(tables.SR_POINTS)}")
    value = metrics.get("l2_mm_mean")
    if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)):
        raise UserError(f"{path}: field 'l2_mm_mean' is not a finite number ({value!r})")
    return metrics


def collect_runs(runs_root: Path, task: str, datasets: Sequence[str], methods: Sequence[str],
                 strict: bool = True) -> list[Run]:
    """Runs of ``task`` for every dataset × method; missing ones raise (strict) or are marked."""
    runs, missing = [], []
    for ds in datasets:
        for method in methods:
            d = run_dir(runs_root, task, ds, method)
            path = d / "metrics.json"
            if path.is_file():
                timing = None
                if (d / "timing.json").is_file():
                    try:
                        timing = json.loads((d / "timing.json").read_text())
                    except json.JSONDecodeError:
                        print(f"warning: {d / 'timing.json'}: not valid JSON; device column left empty")
                runs.append(Run(task, ds, method, str(d), load_metrics(path, task), timing))
            else:
                missing.append(str(d))
                runs.append(Run(task, ds, method, str(d), None))
    if missing and strict:
        raise UserError(f"{len(missing)} {task} run folder(s) have no metrics.json: {', '.join(missing)} "
                        "(run `dvc repro`, or pass --allow-missing for a partial report)")
    return runs


def load_qualitative(path: Path) -> dict | None:
    """qualitative.npz (docs/contracts.md): pred, target (V,3) metres, faces (F,3), index, points."""
    if not Path(path).is_file():
        return None
    with np.load(path) as z:
        absent = [k for k in ("pred", "target", "faces") if k not in z.files]
        if absent:
            raise UserError(f"{path}: missing array(s) {', '.join(absent)}")
        out = {k: np.asarray(z[k]) for k in z.files}
    if out["pred"].shape != out["target"].shape or out["pred"].ndim != 2 or out["pred"].shape[1] != 3:
        raise UserError(f"{path}: 'pred' {out['pred'].shape} and 'target' {out['target'].shape} must both be (V, 3)")
    return out


def spherical_item(dataset: str, data_root: Path, size: str) -> dict:
    """The largest part of a dataset's template with its sphere (for the spherical figure)."""
    from data_pipelines.mesh_io import read_mesh

    sphere_path = Path(data_root) / "sphere" / f"{dataset}-{size}" / "sphere.npz"
    template = Path(data_root) / "prepared" / f"{dataset}-{size}" / "template.ply"
    for p in (sphere_path, template):
        if not p.is_file():
            raise UserError(f"{p}: not found (needed for the spherical-coordinates figure)")
    V, F = read_mesh(template)
    with np.load(sphere_path) as z:
        if "part" not in z.files or "sphere" not in z.files:
            raise UserError(f"{sphere_path}: needs arrays 'part' and 'sphere'")
        part, sphere = np.asarray(z["part"]), np.asarray(z["sphere"], dtype=np.float64)
    if len(part) != len(V) or sphere.shape != V.shape:
        raise UserError(f"{sphere_path}: 'part' {part.shape} / 'sphere' {sphere.shape} do not match {template} ({len(V)} vertices)")
    ids, counts = np.unique(part, return_counts=True)
    pid = ids[np.argmax(counts)]
    verts = np.flatnonzero(part == pid)
    local = -np.ones(len(V), dtype=np.int64)
    local[verts] = np.arange(len(verts))
    faces = local[F]
    faces = faces[(faces >= 0).all(axis=1)]
    name = _part_name(sphere_path.parent / "quality.json", int(pid))
    return {"dataset": dataset, "part_name": name, "V": V[verts], "F": faces, "sphere": sphere[verts]}


def _part_name(quality_path: Path, pid: int) -> str:
    try:
        q = json.loads(Path(quality_path).read_text())
        parts = q.get("parts", q) if isinstance(q, dict) else q
        for i, p in enumerate(parts):
            if p.get("part", p.get("part_id", i)) == pid and p.get("name"):
                return str(p["name"])
    except (OSError, ValueError, AttributeError, TypeError):
        pass
    return f"part {pid}"


def find_sweeps(root: Path) -> list[Path]:
    """Folders under ``root`` (itself included) whose sub-folders are sweep jobs."""
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"{root}: sweeps folder not found")
    found = []
    for d in [root, *sorted(p for p in root.rglob("*") if p.is_dir() and p.name != ".hydra")]:
        if ".hydra" in d.parts[len(root.parts):]:
            continue
        if tables.sweep_job_dirs(d):
            found.append(d)
    return found


def sweep_name(root: Path, sweep: Path) -> str:
    rel = sweep.relative_to(root)
    name = "_".join(rel.parts) if rel.parts else root.resolve().name
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in name)


def report_sweeps(sweeps_root: Path, out_root: Path) -> list[Path]:
    """sweep_<name>.csv + sweep_<name>.{png,pdf} for every sweep folder under ``sweeps_root``."""
    out_root = Path(out_root)
    written = []
    sweeps = find_sweeps(sweeps_root)
    if not sweeps:
        raise UserError(f"{sweeps_root}: no sweep folders (folders of job folders with metrics.json) found")
    for sweep in sweeps:
        name = sweep_name(Path(sweeps_root), sweep)
        name = name[len("sweep_"):] if name.startswith("sweep_") else name
        df, swept = tables.sweep_frame(sweep)
        df["sweep"] = name
        written.append(tables.write_csv(df, out_root / "tables" / f"sweep_{name}.csv"))
        written += plots.plot_sweep(df, swept, out_root / "plots" / f"sweep_{name}", name)
    return written


def dvc_experiments(name: str, repo: Path = Path(".")) -> list[tables.Experiment]:
    """The DVC experiments of the queued sweep ``name`` (``dvc exp run --queue -n <name> -S …``
    names them ``<name>-1``, ``<name>-2``, …; a single run is ``<name>``), baseline HEAD.

    ``dvc exp show --json`` lists them with their state; params.yaml and every metrics file are
    read from each experiment's commit with git, whole (``exp show`` leaves out lists such as
    ``l2_mm_per_mesh``, which the 95 % CI needs).
    """
    import re
    import subprocess
    import sys

    repo = Path(repo)
    res = subprocess.run([sys.executable, "-m", "dvc", "exp", "show", "--json"], cwd=repo,
                         capture_output=True, text=True)
    if res.returncode != 0:
        raise UserError(f"{repo}: `dvc exp show --json` failed: {(res.stderr or res.stdout).strip().splitlines()[-1:]}")
    pattern = re.compile(rf"{re.escape(name)}(-\d+)?")
    found, names = [], set()
    for baseline in json.loads(res.stdout or "[]"):
        for exp in baseline.get("experiments") or []:
            names.add(str(exp.get("name")))
            if not pattern.fullmatch(str(exp.get("name"))):
                continue
            rev = exp["revs"][0]
            state = ((exp.get("executor") or {}).get("state") or "success").lower()
            status = "ok" if state == "success" and not rev.get("error") else state
            metrics_files = sorted(((rev.get("data") or {}).get("metrics") or {}))
            params = yaml.safe_load(_git_show(repo, rev["rev"], "params.yaml") or "{}") or {}
            runs = {}
            for path in metrics_files:
                parts = Path(path).parts
                label = "/".join(parts[-4:-1]) if len(parts) >= 4 else path
                text = _git_show(repo, rev["rev"], path)
                runs[label] = json.loads(text) if text else None
            found.append(tables.Experiment(str(exp["name"]), rev["rev"], status, tables._flat_config(params), runs))
    if not found:
        listed = ", ".join(sorted(names)) or "none"
        raise UserError(f"{repo}: no DVC experiment named {name!r} or {name}-<n> "
                        f"(experiments of HEAD: {listed}); queue one with "
                        f"`dvc exp run --queue -n {name} -S …` and `dvc queue start`")
    return sorted(found, key=lambda e: (len(e.name), e.name))


def _git_show(repo: Path, rev: str, path: str) -> str | None:
    import subprocess

    res = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=repo, capture_output=True, text=True)
    return res.stdout if res.returncode == 0 else None


def report_dvc_sweep(name: str, out_root: Path, repo: Path = Path(".")) -> list[Path]:
    """sweep_<name>.csv + sweep_<name>.{png,pdf} from the DVC experiments of the sweep ``name``."""
    df, swept = tables.dvc_sweep_frame(name, dvc_experiments(name, repo))
    out_root = Path(out_root)
    written = [tables.write_csv(df, out_root / "tables" / f"sweep_{name}.csv")]
    written += plots.plot_sweep(df, [*swept, "run"], out_root / "plots" / f"sweep_{name}", name)
    return written


def optional_runs(runs_root: Path, task: str, datasets: Sequence[str], methods: Sequence[str]) -> list[Run]:
    """Runs outside the matrix that the report uses when their folder holds a metrics.json
    (the budget-matched ablation ``sis_wo_fusion_matched``)."""
    found = collect_runs(runs_root, task, datasets, methods, strict=False)
    return [r for r in found if r.metrics is not None]


def report_comparisons(runs: Sequence[Run], out_root: Path, cfg) -> tuple[list[Path], Any]:
    """tables/comparisons.{csv,md}, claims.{csv,md}, plots/learning_curves.{png,pdf} (issue 10)."""
    from benchmarks import claims, comparisons, curves, plots_compare

    records = [comparisons.load_run(Path(r.run_dir), r.metrics, {"task": r.task, "dataset": r.dataset, "method": r.method})
               for r in runs if r.metrics is not None]
    comp = comparisons.comparisons_frame(records, cfg)
    written = comparisons.write_comparisons(comp, Path(out_root) / "tables", cfg)
    written += claims.write_claims(claims.claims_frame(comp, cfg), out_root, cfg)
    lc = []
    for rec in records:
        dirs = [Path(rec.path) / f"seed{s}" for s in rec.seeds] if rec.metrics.get("seeds") else [Path(rec.path)]
        seeds = [curves.read_curve(d) for d in dirs]
        if any(seeds):
            lc.append({"dataset": rec.dataset, "task": rec.task, "method": rec.method,
                       "converged": rec.metrics.get("converged"), "seeds": seeds})
    written += plots_compare.plot_learning_curves(lc, Path(out_root) / "plots" / "learning_curves")
    return written, comp


def report(runs_root: Path, out_root: Path, *, data_root: Path | None = None, size: str | None = None,
           strict: bool = True, sweeps_root: Path | None = None, matrix: dict | None = None,
           compare=None) -> list[Path]:
    """Write every results/ file from the runs under ``runs_root``; returns the paths written."""
    runs_root, out_root = Path(runs_root), Path(out_root)
    matrix = matrix or load_matrix()
    datasets = list(matrix["datasets"])
    tab, fig = out_root / "tables", out_root / "plots"
    written: list[Path] = []

    recon = collect_runs(runs_root, RECONSTRUCTION, datasets, matrix["reconstruction_methods"], strict)
    sr = collect_runs(runs_root, SUPER_RESOLUTION, datasets, matrix["super_resolution_methods"], strict)
    sr += optional_runs(runs_root, SUPER_RESOLUTION, datasets,
                        [m for m in OPTIONAL_SR_METHODS if m not in matrix["super_resolution_methods"]])
    written += tables.write_table1(tables.table1_frame(recon), tab)
    sr_df = tables.super_resolution_frame(sr)
    written += tables.write_super_resolution(sr_df, tab)
    # paired comparisons + claims + learning curves; the SR and ablation figures plot the same paired numbers
    from benchmarks import plots_compare
    from benchmarks.comparisons import CompareConfig

    more, comp = report_comparisons([*recon, *sr], out_root, compare or CompareConfig())
    written += more
    written += plots_compare.plot_paired(comp, "sis_local", ["bci"], fig / "super_resolution",
                                         "Super-resolution: SIS (local) vs barycentric interpolation (BCI)")
    written += plots_compare.plot_paired(comp, "sis_local", ["sis_wo_fusion", *OPTIONAL_SR_METHODS], fig / "ablation",
                                         "Ablation: SIS with vs without feature fusion")
    written += tables.write_per_part(tables.per_part_frame([*recon, *sr]), tab)

    counts, missing_p = {}, []
    for ds in datasets:
        path = Path(runs_root) / "params" / ds / "params.json"
        if path.is_file():
            data = json.loads(path.read_text())
            if not isinstance(data, list):
                raise UserError(f"{path}: expected a JSON list of per-method counts")
            counts[ds] = data
        else:
            missing_p.append(str(path))
    if missing_p and strict:
        raise UserError(f"parameter counts missing: {', '.join(missing_p)} (run `dvc repro count_params`, "
                        "or pass --allow-missing)")
    if counts:
        profiles = {tables.profile_name(r.metrics) for r in recon if r.metrics} - {""}
        written += tables.write_params_table(tables.params_frame(counts), tab,
                                             profiles.pop() if len(profiles) == 1 else "")

    entries, missing_q = {}, []
    for ds in datasets:
        entries[ds] = {}
        for m in QUALITATIVE_METHODS:
            q = run_dir(runs_root, SUPER_RESOLUTION, ds, m) / "qualitative.npz"
            entries[ds][m] = load_qualitative(q)
            if entries[ds][m] is None:
                missing_q.append(str(q))
    if missing_q:
        print(f"warning: qualitative figure incomplete, missing {', '.join(missing_q)}")
    written += plots.plot_qualitative(entries, QUALITATIVE_METHODS, fig / "qualitative", missing_q)

    if data_root is not None and size is not None:
        items, quality = [], {}
        for ds in datasets:
            try:
                item = spherical_item(ds, data_root, size)
                qpath = Path(data_root) / "sphere" / f"{ds}-{size}" / "quality.json"
                if not qpath.is_file():
                    raise UserError(f"{qpath}: not found (needed for the parameterisation quality table)")
                quality[ds] = json.loads(qpath.read_text())
                items.append(item)
            except UserError as exc:
                if strict:
                    raise
                print(f"warning: {ds} left out of the spherical figure and quality table: {exc}")
        if items:
            written += plots.plot_spherical(items, fig / "spherical")
            written += tables.write_quality(tables.quality_frame(quality), tab)
    if sweeps_root is not None:
        written += report_sweeps(sweeps_root, out_root)
    written.append(write_readme(out_root, data_root is not None and size is not None))
    return written


README = """\
# results/

Generated by `python -m benchmarks.report` (the `report` stage of `dvc.yaml`) from the runs'
`metrics.json`; do not edit by hand. Regenerate everything with `dvc repro` (default `quick`
profile) or `dvc exp run -S profile=paper`; the profile each table used is printed above it.
Our numbers are on the procedural datasets (synth_face stands in for COMA, synth_body for
DFAUST); the paper's numbers (columns `paper_*`) are on the real datasets and its hardware
(RTX 2080Ti + AMD 3700X), printed for scale only. Errors are in millimetres, times in seconds.

| file | what it shows | made by |
|---|---|---|
| `tables/table1.{csv,md,tex}` | Table I, reconstruction: per dataset × method (LSA-small, FeaStNet, TDeform, SIS) the test-set mean L2 error (mm, ± 95 % CI over test meshes), dense L2 against the continuous ground truth, test-set inference time (s), decoder parameters, ✓/✗ arbitrary resolution, and the paper's values beside them | `report` stage, from `runs/reconstruction/<dataset>/<method>/metrics.json` |
| `tables/super_resolution.{csv,md,tex}` | super-resolution L2 (mm) per dataset × method (SIS local, SIS w/o fusion, BCI) × input points (500, 1000, 1500 nominal) | `report` stage, from `runs/super_resolution/<dataset>/<method>/metrics.json` |
| `tables/comparisons.{csv,md}` | paired comparisons of the methods the paper compares (SIS vs LSA-small, FeaStNet, TDeform: L2 and inference time; SIS local vs BCI and vs SIS w/o fusion per input size): mean per-mesh difference A − B with its 95 % CI (paired bootstrap over test meshes, nested over seeds), the CI over seeds, and a verdict `A better` / `B better` / `no significant difference` | `report` stage (`benchmarks/comparisons.py`), settings in `conf/report.yaml` |
| `claims.{csv,md}` | the paper's claims C1…C7 with the paper's evidence, ours (paired differences, profile, seeds, converged) and a verdict `reproduced` / `contradicted` / `inconclusive: <why>` | `report` stage (`benchmarks/claims.py`), from the comparisons |
| `plots/learning_curves.{png,pdf}` | validation L2 per epoch of every trained run, one panel per dataset × task († = not converged) | `report` stage, from each run's DVCLive curves (`dvclive/`) |
| `curves/<task>/<dataset>/<method>[/seed<k>]/*.tsv` | DVCLive learning curves (train_loss, val_l2_mm, lr, epoch_s per epoch): `dvc plots show` | the `train_*` stages |
| `tables/per_part.{csv,md}` | L2 (mm) per template part (head, eyes / torso, limbs) for every run: where each method's error comes from | `report` stage, from each run's `l2_mm_by_part` |
| `tables/params.{csv,md}` | decoder / total parameter counts of every method against the scaled paper budget (±1 %), with the solved widths | `report` stage, from `runs/params/<dataset>/params.json` (`count_params` stage: `python -m benchmarks.params`) |
| `tables/parameterization_quality.{csv,md}` | spherical-map quality per closed part (flips, angle error, area distortion, centring, method, seconds) | `report` stage, from `data/sphere/<dataset>-<size>/quality.json` |
| `plots/super_resolution.{png,pdf}` | L2 vs input points, SIS (local) vs BCI, one panel per dataset, and below it the paired difference with its CI and verdict (the numbers of `comparisons.csv`) | `report` stage |
| `plots/ablation.{png,pdf}` | the same for SIS with vs without feature fusion (decoder parameter counts in the legend; the budget-matched SIS w/o when its run exists) | `report` stage |
| `plots/qualitative.{png,pdf}` | per-vertex error colour maps of test mesh 0, SIS (local) vs BCI, 1000 input points | `report` stage, from each run's `qualitative.npz` |
| `plots/spherical.{png,pdf}` | the largest part of each template coloured by θ̂ and φ̂ (paper Eq. 2), on the mesh and on its sphere | `report` stage, from `data/sphere/…/sphere.npz` + the template |
| `tables/sweep_<name>.csv`, `plots/sweep_<name>.{png,pdf}` | one row per job of a Hydra sweep, or per experiment × run of a queued DVC sweep (swept keys + metrics); plot: L2 vs the first swept key | `python -m benchmarks.report --no-runs --sweeps <sweep root>` or `--dvc-sweep <name>` (not a DVC stage) |
| `plots/dataset_<name>.png` | previews of the procedural templates (coloured by part) and a few frames | `python -m data_pipelines.synthetic.preview --out results/plots` (not a DVC stage) |
| `runs/<task>/<dataset>/<method>/metrics.json` | each pipeline run's metrics (copied from `runs/`, kept in git for `dvc metrics show` / `dvc exp show`) | the `train_*` stages |

CSV files hold plain numbers at full precision (empty cell = missing, see the `status` column);
Markdown and LaTeX (booktabs; `\\usepackage{booktabs,amssymb}`) are the rounded, human views.
"""


def write_readme(out_root: Path, with_data: bool) -> Path:
    path = Path(out_root) / "README.md"
    with atomic_path(path) as tmp:
        tmp.write_text(README, encoding="utf-8")
    return path


def main(argv: Sequence[str] | None = None) -> list[Path]:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.report", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=Path("runs"), help="runs root: <runs>/<task>/<dataset>/<method>/")
    ap.add_argument("--out", type=Path, default=Path("results"), help="output root (tables/, plots/, README.md)")
    ap.add_argument("--data", type=Path, default=None, help="data root (sphere/, prepared/) for the spherical figure and quality table")
    ap.add_argument("--size", default=None, help="dataset size of the prepared data (tiny|small|full)")
    ap.add_argument("--sweeps", type=Path, default=None, help="also aggregate every sweep folder under this root")
    ap.add_argument("--dvc-sweep", metavar="NAME", default=None,
                    help="also aggregate the DVC experiments NAME, NAME-1, NAME-2, … (a queued sweep)")
    ap.add_argument("--no-runs", action="store_true", help="only aggregate --sweeps / --dvc-sweep")
    ap.add_argument("--allow-missing", action="store_true", help="partial tables with 'missing' rows instead of an error")
    ap.add_argument("--compare-config", type=Path, default=COMPARE_CONFIG,
                    help="YAML with a 'compare' node: paired-comparison and claim settings (default conf/report.yaml)")
    args = ap.parse_args(argv)
    if args.no_runs:
        if args.sweeps is None and args.dvc_sweep is None:
            ap.error("--no-runs needs --sweeps or --dvc-sweep")
        written = report_sweeps(args.sweeps, args.out) if args.sweeps is not None else []
    else:
        if (args.data is None) != (args.size is None):
            ap.error("--data and --size go together")
        written = report(args.runs, args.out, data_root=args.data, size=args.size,
                         strict=not args.allow_missing, sweeps_root=args.sweeps,
                         compare=load_compare_config(args.compare_config))
    if args.dvc_sweep is not None:
        written += report_dvc_sweep(args.dvc_sweep, args.out)
    for p in written:
        print(p)
    return written


if __name__ == "__main__":
    report_user_errors(main)()
