"""Regenerate results/ (tables, plots, README) from the runs' metrics.json.

    python -m benchmarks.report --runs runs --out results --data data --size small
    python -m benchmarks.report --no-runs --sweeps multirun --out results     # Hydra sweeps only
    python -m benchmarks.report --no-runs --dvc-sweep lr --out results        # DVC queued sweep "lr"

Runs are found by what they are, not by a list: ``discover_runs`` reads every ``metrics.json``
under ``--runs`` (its dataset, size, profile, task, method and seed labels; ``run.json`` where a
label is absent), so any method trained into the runs root — the user's own included — appears in
the tables. The layout (``benchmarks/layout.py``) is
``<runs>/<profile>/<dataset>-<size>/<task>/<method>/seed<k>/``; ``--runs runs`` (the standalone
default) and ``--runs runs/<profile>`` both work. One report covers one profile: a root holding
several is an error naming them (choose one with ``--profile``). Two runs of the same task, dataset
and method (other seeds or configs) are an error naming both. The tables span every discovered
dataset × method of a task; a missing combination is an error naming the folder it is expected in
(``--allow-missing``: partial tables whose missing rows say ``missing``).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
import yaml

from benchmarks import paper, plots, tables
from benchmarks.tables import Run
from data_pipelines.errors import UserError, report_user_errors
from data_pipelines.mesh_io import atomic_path, read_json, staged_files

MATRIX_FILE = Path(__file__).resolve().parent / "stages" / "matrix.yaml"
#: Row order of the tables (presentation only; runs of other datasets / methods follow, sorted).
DATASET_ORDER = ("synth_face", "synth_body", "coma", "dfaust", "npy")
METHOD_ORDER = {
    "reconstruction": ("lsa_small", "feastnet", "tdeform", "sis"),
    "super_resolution": ("sis_local", "sis_wo_fusion", "bci"),
}
#: Overrides that only say where / how a run executes, not what it is (not part of its variant).
_NOT_VARIANT = ("dataset", "method", "task", "profile", "variant", "seed", "seeds", "out_dir", "paths", "hydra",
                "train.device", "train.progress", "train.threads", "train.stop_after_epoch")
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
    """The DVC pipeline's experiment matrix (datasets, methods per task); the report does not use it."""
    return yaml.safe_load(Path(path).read_text())["matrix"]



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


@dataclass(frozen=True)
class RunRecord:
    """One run found under a runs root: what it is (from its metrics.json / run.json) and where."""

    dataset: str
    size: str
    profile: str
    task: str
    method: str
    seed: int | None           # None for a multi-seed run
    seeds: tuple[int, ...]     # the seeds of a multi-seed run, () for one seed
    variant: str               # its overrides beyond dataset/method/task/profile/seed ('' = none)
    path: Path
    metrics: dict = field(repr=False, compare=False, default_factory=dict)

    @property
    def key(self) -> tuple[str, str, str]:
        return self.task, self.dataset, self.method



def _variant(run: Path) -> str:
    """The run's own overrides (``.hydra/overrides.yaml``) that change what it computes."""
    path = Path(run) / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return ""
    try:
        overrides = yaml.safe_load(path.read_text()) or []
    except yaml.YAMLError:
        return ""
    keep = []
    for o in map(str, overrides):
        key = o.split("=", 1)[0].lstrip("+~")
        if not any(key == k or key.startswith(k + ".") for k in _NOT_VARIANT):
            keep.append(o)
    return ",".join(sorted(keep))


def _labels(path: Path, metrics: Mapping[str, Any]) -> dict[str, Any]:
    """dataset, size, profile, task, method, seed, seeds of a run: metrics.json, else its run.json."""
    cfg = {}
    run_json = path.parent / "run.json"
    if run_json.is_file():
        cfg = (read_json(run_json) or {}).get("config") or {}
    sub = lambda *keys: _get(cfg, keys)  # noqa: E731
    out = {
        "dataset": metrics.get("dataset") or sub("dataset", "name"),
        "size": metrics.get("size") or sub("dataset", "size"),
        "profile": tables.profile_name(metrics, variant=False) or sub("profile_name"),
        "task": metrics.get("task") or sub("task", "name"),
        "method": metrics.get("method") or sub("method", "name"),
    }
    absent = [k for k, v in out.items() if v in (None, "")]
    if absent:
        raise UserError(f"{path}: missing field(s) {', '.join(absent)} (and no run.json saying them): "
                        "cannot tell which run this is")
    out = {k: str(v) for k, v in out.items()}
    seeds = metrics.get("seeds") or ()
    out["seeds"] = tuple(int(x) for x in seeds)
    seed = metrics.get("seed", sub("seed"))
    out["seed"] = None if out["seeds"] or seed is None else int(seed)
    return out


def _get(d: Mapping, keys: Sequence[str]):
    for k in keys:
        if not isinstance(d, Mapping) or k not in d:
            return None
        d = d[k]
    return d


def discover_runs(root: Path) -> list[RunRecord]:
    """Every run under ``root``: each folder with a ``metrics.json``, except the seed folders a
    multi-seed run aggregates (``<run>/seed<k>/`` with k in its ``seeds``), Hydra sweep jobs
    (folders under a ``multirun.yaml``: ``--sweeps`` reports those), hidden folders (``.hydra``,
    ``.inprogress``: DVC-launched runs not finished yet) and a run's DVCLive folder (``dvclive/``, whose
    metrics.json holds the last epoch's curve values) and the sphere-map comparison's runs
    (``sphere_map/`` directly under ``root``: ``sphere_map_comparison`` reports them). Sorted by path."""
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"{root}: runs folder not found")
    # hidden folders (.hydra, the DVC launcher's unfinished .inprogress/ runs) hold no finished run
    # <results>/runs/sphere_map/ holds the sphere-map comparison's runs (SPHERE_MAP_RUNS), reported on their own
    paths = sorted(p for p in root.rglob("metrics.json")
                   if not any(part.startswith(".") or part == "dvclive" for part in p.relative_to(root).parts)
                   and p.relative_to(root).parts[0] != SPHERE_MAP_RUNS.name
                   and not any((q / "multirun.yaml").is_file() for q in p.parents if q == root or root in q.parents))
    found = []
    for path in paths:
        metrics = read_json(path)
        if not isinstance(metrics, dict):
            raise UserError(f"{path}: expected a JSON object")
        found.append(RunRecord(**_labels(path, metrics), variant=_variant(path.parent), path=path.parent,
                               metrics=metrics))
    aggregated = {(r.path / f"seed{s}") for r in found for s in r.seeds}
    return [r for r in found if r.path not in aggregated]


def select_runs(records: Sequence[RunRecord], root: Path, profile: str | None = None) -> list[RunRecord]:
    """The runs one report covers: one profile (``profile``, else the only one there is), one run
    per (task, dataset, method); anything else is one clear error."""
    if not records:
        raise UserError(f"{root}: no runs found (no metrics.json under it; runs are written to "
                        "<runs>/<profile>/<dataset>-<size>/<task>/<method>/seed<k>/)")
    by_profile: dict[str, list[RunRecord]] = {}
    for r in records:
        by_profile.setdefault(r.profile, []).append(r)
    if profile is not None:
        if profile not in by_profile:
            raise UserError(f"{root}: no runs of profile {profile!r} (profiles there: {', '.join(sorted(by_profile))})")
        records = by_profile[profile]
    elif len(by_profile) > 1:
        listed = "; ".join(f"{p}: {len(rs)} run(s), e.g. {rs[0].path}" for p, rs in sorted(by_profile.items()))
        raise UserError(f"{root}: holds runs of {len(by_profile)} profiles ({listed}); a report covers one: "
                        f"pass --profile <name> or --runs {Path(root) / '<profile>'}")
    by_key: dict[tuple, list[RunRecord]] = {}
    for r in records:
        by_key.setdefault(r.key, []).append(r)
    dupes = {k: rs for k, rs in by_key.items() if len(rs) > 1}
    if dupes:
        def what(r: RunRecord) -> str:
            parts = [f"size {r.size}", f"seeds {list(r.seeds)}" if r.seeds else f"seed {r.seed}"]
            if r.variant:
                parts.append(r.variant)
            return f"{r.path} ({', '.join(parts)})"
        listed = "; ".join(f"{'/'.join(k)}: " + ", ".join(what(r) for r in rs) for k, rs in sorted(dupes.items()))
        raise UserError(f"{root}: several runs of the same task/dataset/method ({listed}); a table row is one "
                        "run: keep one, report the others from another --runs root, or aggregate seeds with "
                        "seeds=[...] (finished seed folders are reused)")
    unknown = sorted({r.task for r in records} - set(REQUIRED))
    if unknown:
        print(f"warning: runs of task(s) {', '.join(unknown)} are not in any table")
    return [r for r in records if r.task in REQUIRED]


def _ordered(names, order: Sequence[str]) -> list[str]:
    names = set(names)
    return [n for n in order if n in names] + sorted(names - set(order))


def run_timing(path: Path, metrics: Mapping[str, Any] | None) -> dict | None:
    """The run's timing.json (its ``environment`` names the device column); for a run of several
    seeds, which has none of its own, its seeds' (``seed<k>/timing.json``) when they agree on the
    device, else one whose environment lists the devices they ran on."""
    seeds = (metrics or {}).get("seeds") or []
    paths = [path / "timing.json"] if (path / "timing.json").is_file() or not seeds else \
        [path / f"seed{int(s)}" / "timing.json" for s in seeds]
    found = []
    for p in paths:
        if not p.is_file():
            continue
        try:
            found.append(json.loads(p.read_text()))
        except json.JSONDecodeError:
            print(f"warning: {p}: not valid JSON; device column left empty")
    if not found:
        return None
    devices = list(dict.fromkeys(tables.device_name({}, t) for t in found))
    if len(devices) == 1:
        return found[0]
    return {"environment": {"device": "mixed: " + " / ".join(d or "?" for d in devices)}}


def collect_runs(records: Sequence[RunRecord], task: str, datasets: Sequence[str], strict: bool = True) -> list[Run]:
    """The ``task`` table's runs: every dataset × method seen for the task; absent ones raise
    (strict) or are marked missing."""
    mine = {(r.dataset, r.method): r for r in records if r.task == task}
    methods = _ordered({m for _, m in mine}, METHOD_ORDER.get(task, ()))
    runs, missing = [], []
    for ds in datasets:
        for method in methods:
            r = mine.get((ds, method))
            if r is None and method in OPTIONAL_SR_METHODS:   # reported only where its run exists
                continue
            if r is None:
                where = _expected_dir(records, ds, task, method)
                missing.append(str(where))
                runs.append(Run(task, ds, method, str(where), None))
                continue
            metrics = load_metrics(r.path / "metrics.json", task)
            runs.append(Run(task, ds, method, str(r.path), metrics, run_timing(r.path, metrics)))
    if missing and strict:
        raise UserError(f"{len(missing)} {task} run(s) missing: no metrics.json in {', '.join(missing)} "
                        "(train them, run `dvc repro`, or pass --allow-missing for a partial report)")
    return runs


def _group_dir(records: Sequence[RunRecord], dataset: str) -> Path | None:
    """``<runs>/<profile>/<dataset>-<size>`` of a dataset's runs, where they follow the layout."""
    for r in records:
        for d in r.path.parents:
            if r.dataset == dataset and d.name == f"{r.dataset}-{r.size}":
                return d
    return None


def _expected_dir(records: Sequence[RunRecord], dataset: str, task: str, method: str) -> Path:
    g = _group_dir(records, dataset)
    return g / task / method if g is not None else Path(task) / dataset / method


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


def check_data_matches_runs(data_root: Path, dataset: str, size: str, runs: Sequence["Run"]) -> None:
    """``--data``'s sphere map of ``dataset`` must be the one the runs were scored on: the same number
    of vertices and of parts (``l2_mm_by_part``) — else one UserError naming both (e.g. the paper
    variant's 6-part body under the reference variant's 10-part runs: use ``--data data/reference``)."""
    path = Path(data_root) / "sphere" / f"{dataset}-{size}" / "sphere.npz"
    if not path.is_file():
        return
    with np.load(path) as z:
        part = np.asarray(z["part"])
    n_parts, n_vertices = len(np.unique(part)), len(part)
    for r in runs:
        m = r.metrics or {}
        if r.dataset != dataset or not m:
            continue
        by_part, nv = m.get("l2_mm_by_part"), m.get("n_vertices")
        got_parts = len(by_part) if isinstance(by_part, dict) and by_part else None
        if (got_parts is not None and got_parts != n_parts) or (nv is not None and int(nv) != n_vertices):
            variant = m.get("variant")
            hint = (f"; runs of variant={variant} read their data from data/{variant}" if variant and variant != "paper"
                    else "")
            raise UserError(f"--data {data_root}: {path} has {n_parts} parts and {n_vertices} vertices, but "
                            f"{r.run_dir} was scored on {got_parts} parts and {int(nv) if nv is not None else None} vertices: not the data of "
                            f"these runs{hint}")


def drawn_points(data_root: Path | None, dataset: str, size: str, scaled: Mapping[str, Any]) -> dict[str, int]:
    """The input points a super-resolution model really receives, per nominal count: the sum over parts
    of the sampler's per-part counts (``SuperResolutionSampler.counts``: max(4, round(n·|part|/V)),
    capped) for the scaled count n a run records in metrics.json ``points`` — e.g. 181 scaled → 182
    drawn on synth_body small. {} without the sphere map."""
    from data_pipelines.sampling import SuperResolutionSampler

    path = Path(data_root) / "sphere" / f"{dataset}-{size}" / "sphere.npz" if data_root is not None else None
    if path is None or not path.is_file() or not scaled:
        return {}
    with np.load(path) as z:
        sampler = SuperResolutionSampler(np.asarray(z["part"]), np.asarray(z["sphere"], dtype=np.float64))
    return {str(k): int(sampler.counts(int(v)).sum()) for k, v in scaled.items()}


def _part_name(quality_path: Path, pid: int) -> str:
    try:
        q = json.loads(Path(quality_path).read_text())
        parts = q.get("parts", q) if isinstance(q, dict) else q
        for i, p in enumerate(parts):
            if p.get("part", p.get("part_id", i)) == pid and p.get("name"):
                return str(p["name"])
    except (OSError, ValueError, AttributeError, TypeError):
        pass
    return f"component{pid}"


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


SPHERE_MAP_RUNS = Path("runs") / "sphere_map"   # under the results root: <map>/<task>/<dataset>/<method>/metrics.json


def sphere_map_root(runs_root: Path, out_root: Path) -> Path | None:
    """Where the sphere-map comparison runs are: ``<runs>/sphere_map`` (``--runs results/runs``, a
    report regenerated elsewhere from git) or ``<out>/runs/sphere_map`` (the report in place); None."""
    for root in (Path(runs_root) / SPHERE_MAP_RUNS.name, Path(out_root) / SPHERE_MAP_RUNS):
        if root.is_dir():
            return root
    return None


def sphere_map_comparison(root: Path | None):
    """Per-part rows of the committed sphere-map comparison runs under ``root`` (results/runs/sphere_map/,
    issue 9: the same runs with sphere_map=auto and =balanced; commands in results/README.md)."""
    runs = []
    for path in sorted(root.glob("*/*/*/*/metrics.json")) if root is not None else []:
        _, task, ds, method = path.parent.relative_to(root).parts
        runs.append(Run(task, ds, method, str(path.parent), load_metrics(path, task)))
    return tables.per_part_frame(runs, source="sphere-map comparison (results/runs/sphere_map)")


def published_dir(run: Run, out_root: Path) -> str:
    """Where git holds ``run``'s metrics: the run's own folder when it is in the published layout
    (``<results>/runs/<task>/<dataset>/<method>``: a report regenerated from the published runs), else
    ``<out_root>/runs/<task>/<dataset>/<method>`` (the train stage's copy, ``benchmarks/stages/launch.py``
    ``publish_metrics``) when its metrics.json is the run's byte for byte, else '' (a run that only
    exists in the local ``runs/``)."""
    src = Path(run.run_dir)
    if len(src.parts) >= 4 and src.parts[-4] == "runs" and src.parts[-3] == run.task and src.parts[-2] == run.dataset:
        return str(src)
    dst = Path(out_root) / "runs" / run.task / run.dataset / run.method
    a, b = src / "metrics.json", dst / "metrics.json"
    return str(dst) if a.is_file() and b.is_file() and a.read_bytes() == b.read_bytes() else ""


def report_comparisons(runs: Sequence[Run], out_root: Path, cfg, published: Mapping[str, str] | None = None
                       ) -> tuple[list[Path], Any]:
    """tables/comparisons.{csv,md}, claims.{csv,md}, plots/learning_curves.{png,pdf} (issue 10), written
    under ``out_root``; ``published``: run folder → its copy in git (``published_dir``), for the
    ``a_published`` / ``b_published`` columns."""
    from benchmarks import claims, comparisons, curves, plots_compare

    records = [comparisons.load_run(Path(r.run_dir), r.metrics, {"task": r.task, "dataset": r.dataset, "method": r.method})
               for r in runs if r.metrics is not None]
    comp = comparisons.comparisons_frame(records, cfg)
    for side in ("a", "b"):
        comp[f"{side}_published"] = [(published or {}).get(str(x), "") for x in comp[f"{side}_run"]]
    written = comparisons.write_comparisons(comp, Path(out_root) / "tables", cfg)
    written += claims.write_claims(claims.claims_frame(comp, cfg), out_root, cfg,
                                   datasets=list(dict.fromkeys(comp["dataset"])) if len(comp) else [])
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
           strict: bool = True, sweeps_root: Path | None = None, profile: str | None = None,
           compare=None) -> list[Path]:
    """Write every results/ file from the runs found under ``runs_root`` (``discover_runs``; one
    profile: ``profile`` or the only one there); returns the paths written. All or nothing: the
    files are made in a staging folder and moved into ``out_root`` once every one of them is made,
    so an error (bad input, a failing plot) leaves the previous results as they were."""
    out_root = Path(out_root)
    with staged_files(out_root) as stage:
        written = _write_report(Path(runs_root), out_root, stage, data_root=data_root, size=size, strict=strict,
                                sweeps_root=sweeps_root, profile=profile, compare=compare)
        written = [out_root / Path(p).relative_to(stage) for p in written]
    return written


def _write_report(runs_root: Path, out_root: Path, stage: Path, *, data_root, size, strict, sweeps_root, profile,
                  compare) -> list[Path]:
    """``report``'s work: reads the committed comparison runs under ``out_root``, writes under ``stage``."""
    records = select_runs(discover_runs(runs_root), runs_root, profile)
    smap = sphere_map_root(runs_root, out_root)
    datasets = _ordered({r.dataset for r in records}, DATASET_ORDER)
    sizes = {ds: sorted({r.size for r in records if r.dataset == ds}) for ds in datasets}
    tab, fig = stage / "tables", stage / "plots"
    written: list[Path] = []

    recon = collect_runs(records, RECONSTRUCTION, datasets, strict)
    sr = collect_runs(records, SUPER_RESOLUTION, datasets, strict)
    # the profile (and variant) labels of the runs: the README and the quality table carry them
    labels = sorted({tables.profile_name(r.metrics) for r in [*recon, *sr] if r.metrics} - {""})
    counts, missing_p = {}, []
    for ds in datasets:
        g = _group_dir(records, ds)
        path = (g if g is not None else runs_root / f"{ds}-{sizes[ds][0]}") / "params" / "params.json"
        if path.is_file():
            data = read_json(path)
            if not isinstance(data, list):
                raise UserError(f"{path}: expected a JSON list of per-method counts")
            counts[ds] = data
        else:
            missing_p.append(str(path))
    if missing_p and strict:
        raise UserError(f"parameter counts missing: {', '.join(missing_p)} (run `dvc repro count_params` or "
                        "`python -m benchmarks.params dataset=<d> profile=<p>`, or pass --allow-missing)")

    # out_root, not stage: the published copies are the train stages' (already in place)
    pub = {r.run_dir: published_dir(r, out_root) for r in [*recon, *sr]}
    t1 = tables.table1_frame(recon)
    t1["published"] = [pub.get(d, "") for d in t1["run_dir"]]
    written += tables.write_table1(t1, tab)
    sr_df = tables.super_resolution_frame(sr)
    sr_df["published"] = [pub.get(d, "") for d in sr_df["run_dir"]]
    # scaled counts (metrics.json `points`) and what the sampler draws for them (per-part rounding)
    scaled = {(r.dataset, r.method): (r.metrics or {}).get("points") or {} for r in sr}
    if data_root is not None:
        for ds in datasets:
            check_data_matches_runs(data_root, ds, size or sizes[ds][0], [*recon, *sr])
    drawn = {ds: drawn_points(data_root, ds, size or sizes[ds][0],
                              next((v for (d, _), v in scaled.items() if d == ds and v), {})) for ds in datasets}
    sr_df["points_scaled"] = [scaled.get((d, m), {}).get(str(p)) for d, m, p in zip(sr_df["dataset"], sr_df["method"], sr_df["points"])]
    sr_df["points_drawn"] = [drawn.get(d, {}).get(str(p)) for d, p in zip(sr_df["dataset"], sr_df["points"])]
    written += tables.write_super_resolution(sr_df, tab)
    # paired comparisons + claims + learning curves; the SR and ablation figures plot the same paired numbers
    from benchmarks import plots_compare
    from benchmarks.comparisons import CompareConfig

    more, comp = report_comparisons([*recon, *sr], stage, compare or CompareConfig(), published=pub)
    written += more
    written += plots_compare.plot_paired(comp, "sis_local", ["bci"], fig / "super_resolution",
                                         "Super-resolution: SIS (local) vs barycentric interpolation (BCI)")
    written += plots_compare.plot_paired(comp, "sis_local", ["sis_wo_fusion", *OPTIONAL_SR_METHODS], fig / "ablation",
                                         "Ablation: SIS with vs without feature fusion")
    written += tables.write_per_part(pd.concat([tables.per_part_frame([*recon, *sr]), sphere_map_comparison(smap)],
                                               ignore_index=True), tab)

    if counts:
        profiles = {tables.profile_name(r.metrics) for r in recon if r.metrics} - {""}
        written += tables.write_params_table(tables.params_frame(counts), tab,
                                             profiles.pop() if len(profiles) == 1 else "")

    entries, missing_q = {}, []
    by_key = {r.key: r for r in records}
    for ds in datasets:
        entries[ds] = {}
        for m in QUALITATIVE_METHODS:
            r = by_key.get((SUPER_RESOLUTION, ds, m))
            folder = r.path if r is not None else _expected_dir(records, ds, SUPER_RESOLUTION, m)
            if r is not None and r.seeds:      # a multi-seed run: its first seed's prediction
                folder = r.path / f"seed{r.seeds[0]}"
            q = folder / "qualitative.npz"
            entries[ds][m] = load_qualitative(q)
            if entries[ds][m] is None:
                missing_q.append(str(q))
            elif r is not None:            # label the figure with what the run really used
                nominal = entries[ds][m].get("points")
                actual = (drawn.get(ds, {}).get(str(int(nominal))) or (r.metrics.get("points") or {}).get(str(int(nominal)))
                          if nominal is not None else None)
                if actual is not None:
                    entries[ds][m]["actual_points"] = int(actual)
                entries[ds][m]["profile"] = r.profile
    if missing_q:
        print(f"warning: qualitative figure incomplete, missing {', '.join(missing_q)}")
    written += plots.plot_qualitative(entries, QUALITATIVE_METHODS, fig / "qualitative", missing_q)

    if data_root is not None:
        items, quality = [], {}
        for ds in datasets:
            ds_size = size or sizes[ds][0]
            try:
                item = spherical_item(ds, data_root, ds_size)
                qpath = Path(data_root) / "sphere" / f"{ds}-{ds_size}" / "quality.json"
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
            sources = [str(Path(data_root) / "sphere" / f"{ds}-{size or sizes[ds][0]}" / "quality.json") for ds in quality]
            written += tables.write_quality(tables.quality_frame(quality), tab, ", ".join(labels), sources)
    if sweeps_root is not None:
        written += report_sweeps(sweeps_root, stage)
    written.append(write_readme(stage, readme_text(out_root, labels, sphere_map_sentence(smap), smap is not None,
                                                       datasets)))
    return written


README = """\
# results/

Generated by `python -m benchmarks.report` (the `report` stage of `dvc.yaml`) from the runs'
`metrics.json`; do not edit by hand. Regenerate everything with `dvc repro` (default `quick`
profile) or `dvc exp run -S profile=paper`; the profile each table used is printed above it.
{data_sentence}

| file | what it shows | made by |
|---|---|---|
| `tables/table1.{csv,md,tex}` | Table I, reconstruction: per dataset × method (LSA-small, FeaStNet, TDeform, SIS) the test-set mean L2 error (mm, ± 95 % CI over test meshes), dense L2 against the continuous ground truth, test-set inference time (s), decoder parameters, ✓/✗ arbitrary resolution, and the paper's values beside them (CSV: `l2_mm_median`, `l2_mm_std` over the per-mesh errors and `l2_mm_vertex_median`, `l2_mm_vertex_std` over every test vertex, COMA's convention; a multi-seed run's are its seeds' values averaged) | `report` stage, from `runs/<profile>/<dataset>-<size>/reconstruction/<method>/seed<k>/metrics.json` (every run found there) |
| `tables/super_resolution.{csv,md,tex}` | super-resolution L2 (mm) per dataset × method (SIS local, SIS w/o fusion, BCI) × input points (500, 1000, 1500 nominal) | `report` stage, from `runs/<profile>/<dataset>-<size>/super_resolution/<method>/seed<k>/metrics.json` |
| `tables/comparisons.{csv,md}` | paired comparisons of the methods the paper compares (SIS vs LSA-small, FeaStNet, TDeform: L2 and inference time; SIS local vs BCI and vs SIS w/o fusion per input size): mean per-mesh difference A − B with its 95 % CI (paired bootstrap over test meshes, nested over seeds), the CI over seeds, and a verdict `A better` / `B better` / `no significant difference` | `report` stage (`benchmarks/comparisons.py`), settings in `conf/report.yaml` |
| `claims.{csv,md}` | the paper's claims C1…C7 with the paper's evidence, ours (paired differences, profile, seeds, converged) and a verdict `reproduced` / `contradicted` / `inconclusive: <why>` | `report` stage (`benchmarks/claims.py`), from the comparisons |
| `plots/learning_curves.{png,pdf}` | validation L2 per epoch of every trained run, one panel per dataset × task († = not converged) | `report` stage, from each run's DVCLive curves (`dvclive/`) |
| `curves/<task>/<dataset>/<method>/seed<k>/*.tsv` | DVCLive learning curves (train_loss, val_l2_mm, lr, epoch_s per epoch): `dvc plots show` | the `train_*` stages |
| `tables/per_part.{csv,md}` | L2 (mm) per template part (head, eyes / torso, limbs) for every run: where each method's error comes from; column `sphere_map` (auto = the paper's conformal map, balanced = area-corrected){per_part_sphere_map} | `report` stage, from each run's `l2_mm_by_part` |
| `tables/params.{csv,md}` | decoder / total parameter counts of every method against the scaled paper budget (±1 %), with the solved widths | `report` stage, from `runs/<profile>/<dataset>-<size>/params/params.json` (`count_params` stage: `python -m benchmarks.params`) |
| `tables/parameterization_quality.{csv,md}` | spherical-map quality per closed part (flips, angle error, area distortion, centring, method, seconds) | `report` stage, from `data/sphere/<dataset>-<size>/quality.json` |
| `plots/super_resolution.{png,pdf}` | L2 vs input points, SIS (local) vs BCI, one panel per dataset, and below it the paired difference with its CI and verdict (the numbers of `comparisons.csv`) | `report` stage |
| `plots/ablation.{png,pdf}` | the same for SIS with vs without feature fusion (decoder parameter counts in the legend; the budget-matched SIS w/o when its run exists) | `report` stage |
| `plots/qualitative.{png,pdf}` | per-vertex error colour maps of test mesh 0, SIS (local) vs BCI, 1000 input points | `report` stage, from each run's `qualitative.npz` |
| `plots/spherical.{png,pdf}` | the largest part of each template coloured by θ̂ and φ̂ (paper Eq. 2), on the mesh and on its sphere | `report` stage, from `data/sphere/…/sphere.npz` + the template |
| `tables/sweep_<name>.csv`, `plots/sweep_<name>.{png,pdf}` | one row per job of a Hydra sweep, or per experiment × run of a queued DVC sweep (swept keys + metrics); plot: L2 vs the first swept key | `python -m benchmarks.report --no-runs --sweeps <sweep root>` or `--dvc-sweep <name>` (not a DVC stage) |
{optional_rows}| `runs/<task>/<dataset>/<method>/metrics.json` | each pipeline run's metrics (copied from `runs/`, kept in git for `dvc metrics show` / `dvc exp show`; the tables' `published`, `a_published`, `b_published` columns name these copies, `run_dir`, `a_run`, `b_run` the folders the report read), beside it `timing.json` (one seed) or `seed<k>/metrics.json`, `seed<k>/timing.json` (several), and a super-resolution run's `qualitative.npz`: with `curves/`, what `python -m benchmarks.report --runs <this folder>/runs --data data` regenerates every table and plot from | the `train_*` stages |
| `runs/<dataset>-<size>/params/params.json` | each method's decoder / total parameter counts, widths and budget target on that template (the params table's source) | the `count_params` stages |

{sphere_map}{folder}

CSV files hold plain numbers at 10 significant digits (empty cell = missing, see the `status` column);
Markdown and LaTeX (booktabs; `\\usepackage{booktabs,amssymb}`) are the rounded, human views.
"""


def sphere_map_sentence(root: Path | None) -> str:
    """The README's paragraph on the sphere-map comparison runs under ``root``, from their
    metrics.json (empty when there are none)."""
    if root is None:
        return ""
    runs = {(p.parent.relative_to(root).parts[0], p.parent.relative_to(root).parts[1]): read_json(p)
            for p in sorted(root.glob("*/*/synth_body/*/metrics.json"))}
    need = [(m, t) for m in ("auto", "balanced") for t in (RECONSTRUCTION, SUPER_RESOLUTION)]
    if any(k not in runs for k in need):
        return ""

    def l2(m):
        return float(m["l2_mm_by_points"]["1000"]["mean"] if isinstance(m["l2_mm_by_points"]["1000"], dict)
                     else m["l2_mm_by_points"]["1000"]) if "l2_mm_by_points" in m else float(m["l2_mm_mean"])

    def arms(m):
        by = m.get("l2_mm_by_part") or {}
        return "/".join(f"{by[k]:.1f}" for k in ("left_arm", "right_arm") if k in by)

    rec = {k: runs[(k, RECONSTRUCTION)] for k in ("auto", "balanced")}
    sr = {k: runs[(k, SUPER_RESOLUTION)] for k in ("auto", "balanced")}
    better = l2(rec["balanced"]) < l2(rec["auto"]) and l2(sr["balanced"]) < l2(sr["auto"])
    return (f"**Sphere map and SIS (issue 9).** With the area-balanced sphere map (`sphere_map=balanced`) instead "
            f"of the conformal one, SIS on synth_body (quick profile, one seed) goes from {l2(rec['auto']):.2f} to "
            f"{l2(rec['balanced']):.2f} mm (reconstruction; arms {arms(rec['auto'])} → {arms(rec['balanced'])} mm, "
            f"left/right) and SIS (local) from {l2(sr['auto']):.2f} to {l2(sr['balanced']):.2f} mm (1,000 points; "
            f"arms {arms(sr['auto'])} → {arms(sr['balanced'])} mm): "
            + ("better on synth_body; " if better else "not better; ")
            + "the default stays the paper's conformal map unless balanced is measured better on both datasets "
            "(rows `sphere-map comparison` in `tables/per_part.md`; `sh benchmarks/studies/sphere_map.sh`).\n\n")


OPTIONAL_README_ROWS = {"dataset_previews": """| `plots/dataset_<name>.png` | previews of the procedural templates (coloured by part) and a few frames; `dataset_synth_face.png` is generator 5 (lips rolled inward into the mouth, flared saddle neck, like COMA's template) | `python -m data_pipelines.synthetic.preview --out results/plots` (not a DVC stage) |
""", "sphere_map": """| `runs/sphere_map/<map>/<task>/synth_body/<method>/metrics.json` | SIS and SIS (local) on synth_body (quick profile) with the conformal (`auto`) and the area-balanced (`balanced`) sphere map, the same runs otherwise (issue 9) | `sh benchmarks/studies/sphere_map.sh`, then `dvc repro -f -s report` (the report stage alone; not a DVC stage) |
"""}


PROCEDURAL_SENTENCE = """\
Our numbers are on the procedural datasets (synth_face stands in for COMA, synth_body for
DFAUST); the paper's numbers (columns `paper_*`) are on the real datasets and its hardware
(RTX 2080Ti + AMD 3700X), printed for scale only. Errors are in millimetres, times in seconds."""


def data_sentence(datasets: Sequence[str] = ()) -> str:
    """What our numbers are measured on, for the README: the procedural stand-ins (the default text),
    or the datasets found, saying which of them are the paper's own."""
    if all(d in paper.PAPER_DATASET for d in datasets):
        return PROCEDURAL_SENTENCE
    named = [f"{d} (the paper's {paper.REAL_DATASET[d]}: our split, profile and hardware)" if d in paper.REAL_DATASET
             else f"{d} (procedural, stands in for {paper.PAPER_DATASET[d]})" if d in paper.PAPER_DATASET
             else f"{d} (no paper counterpart)" for d in datasets]
    return (f"Our numbers are on {', '.join(named)}; the paper's numbers (columns `paper_*`) are on the real "
            f"datasets and its hardware ({paper.HARDWARE}): errors compare on the same dataset and profile, times "
            "only as ratios. Errors are in millimetres, times in seconds.")


def readme_text(out_root: Path, profiles: Sequence[str], sphere_map: str = "", sphere_map_runs: bool = False,
                datasets: Sequence[str] = ()) -> str:
    """The README of ``out_root``: the file table (the preview and sphere-map rows only where those files
    are there), ``sphere_map`` before its last paragraph, and which profile (and variant) the folder holds."""
    out_root = Path(out_root)
    rows = ""
    if any((out_root / "plots").glob("dataset_*.png")):
        rows += OPTIONAL_README_ROWS["dataset_previews"]
    per_part = ""
    if sphere_map_runs:
        rows += OPTIONAL_README_ROWS["sphere_map"]
        per_part = "; also the rows of the sphere-map comparison (`runs/sphere_map/` below)"
    label = ", ".join(profiles) or "unknown"
    if [p.split(" (")[0] for p in profiles] == ["quick"]:
        folder = ("This folder is the quick profile's (the committed default); the pipeline on another profile "
                  "writes the same files under `results/<profile>/` (`paths.results`), so they never overwrite these.")
    else:
        folder = (f"This folder holds the **{label}** profile's results (`paths.results`); the committed default "
                  "(quick) profile's are in `results/`, and every table here is labelled with its profile.")
    return (README.replace("{optional_rows}", rows).replace("{per_part_sphere_map}", per_part)
            .replace("{data_sentence}", data_sentence(datasets))
            .replace("{sphere_map}", sphere_map).replace("{folder}", folder))


def write_readme(out_root: Path, text: str) -> Path:
    """``<out_root>/README.md`` with ``text`` (``readme_text``)."""
    path = Path(out_root) / "README.md"
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def main(argv: Sequence[str] | None = None) -> list[Path]:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.report", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=Path("runs"),
                    help="runs root (searched for metrics.json): runs/ or runs/<profile>/ (benchmarks/layout.py)")
    ap.add_argument("--profile", default=None, help="report this profile's runs (needed when --runs holds several)")
    ap.add_argument("--out", type=Path, default=Path("results"), help="output root (tables/, plots/, README.md)")
    ap.add_argument("--data", type=Path, default=None, help="data root (sphere/, prepared/) for the spherical figure and quality table")
    ap.add_argument("--size", default=None, help="dataset size of the prepared data (tiny|small|full; default: the runs')")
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
        if args.size is not None and args.data is None:
            ap.error("--size needs --data")
        written = report(args.runs, args.out, data_root=args.data, size=args.size,
                         strict=not args.allow_missing, sweeps_root=args.sweeps, profile=args.profile,
                         compare=load_compare_config(args.compare_config))
    if args.dvc_sweep is not None:
        written += report_dvc_sweep(args.dvc_sweep, args.out)
    for p in written:
        print(p)
    return written


if __name__ == "__main__":
    report_user_errors(main)()
