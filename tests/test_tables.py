"""Table writers (Table I, super-resolution, quality) and sweep aggregation on fake job folders."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from benchmarks import paper, tables
from benchmarks import report as rep
from benchmarks.tables import Run

DATASETS = ("synth_face", "synth_body")


def _metrics(rng, method, task="reconstruction"):
    per_mesh = (0.3 + rng.random(12)).tolist()
    m = {"l2_mm_mean": float(np.mean(per_mesh)), "l2_mm_median": float(np.median(per_mesh)),
         "l2_mm_std": float(np.std(per_mesh)), "l2_mm_per_mesh": per_mesh, "decoder_params": 47_123,
         "total_params": 120_000, "continuous": method in ("sis", "tdeform"), "test_set_inference_s": 0.42,
         "profile": "quick", "data": "procedural", "n_test": 12}
    if m["continuous"]:
        m["dense_l2_mm"] = 0.9
    if task == "super_resolution":
        m["l2_mm_by_points"] = {"500": 1.2, "1000": 0.8, "1500": 0.7}
    return m


@pytest.fixture
def recon_runs():
    rng = np.random.default_rng(1)
    return [Run("reconstruction", ds, m, f"runs/reconstruction/{ds}/{m}", _metrics(rng, m),
                {"environment": {"device": "cpu", "threads": 2}})
            for ds in DATASETS for m in paper.TABLE1_METHODS]


def _md_tables(text: str) -> list[list[str]]:
    blocks, cur = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            cur.append(line)
        elif cur:
            blocks.append(cur)
            cur = []
    if cur:
        blocks.append(cur)
    return blocks


def _check_markdown(text: str) -> None:
    blocks = _md_tables(text)
    assert blocks, "no markdown table"
    for block in blocks:
        widths = {len(re.findall(r"(?<!\\)\|", line)) for line in block}
        assert len(widths) == 1, f"ragged markdown table: {block[:3]}"
        assert re.fullmatch(r"\|(:?-{3,}:?\|)+", block[1]), block[1]


def _check_latex(text: str) -> None:
    assert text.count(r"\begin{tabular}") == text.count(r"\end{tabular}") == 1
    assert r"\toprule" in text and r"\bottomrule" in text and r"\midrule" in text
    spec = re.search(r"\\begin\{tabular\}\{([lcr]+)\}", text).group(1)
    for line in text.splitlines():
        if line.rstrip().endswith(r"\\") and r"\multicolumn" not in line:
            assert len(re.findall(r"(?<!\\)&", line)) == len(spec) - 1, line
    # no unescaped underscores outside math (dataset names are escaped)
    assert not re.search(r"(?<!\\)_", text.split("\n", 1)[1]), "unescaped _ in LaTeX"


def test_table1_columns_rows_and_paper_values(recon_runs, tmp_path):
    df = tables.table1_frame(recon_runs)
    paths = tables.write_table1(df, tmp_path)
    assert [p.name for p in paths] == ["table1.csv", "table1.md", "table1.tex"]
    csv = pd.read_csv(tmp_path / "table1.csv")
    assert list(csv.columns[:9]) == ["dataset", "method", "continuous", "l2_mm", "time_s", "params",
                                     "paper_l2_mm", "paper_time_s", "paper_params"]
    for col in ("l2_mm_ci95", "dense_l2_mm", "paper_dataset", "profile"):
        assert col in csv.columns
    assert len(csv) == 8
    assert set(zip(csv.dataset, csv.method)) == {(d, m) for d in DATASETS for m in paper.TABLE1_METHODS}
    for col in ("l2_mm", "time_s", "params", "paper_l2_mm", "paper_time_s", "paper_params", "l2_mm_ci95"):
        assert np.isfinite(csv[col].astype(float)).all(), col
    sis_face = csv[(csv.dataset == "synth_face") & (csv.method == "sis")].iloc[0]
    assert (sis_face.paper_l2_mm, sis_face.paper_time_s, sis_face.paper_params, sis_face.paper_dataset) == \
        (0.179, 5.357, 378000, "COMA")
    lsa_body = csv[(csv.dataset == "synth_body") & (csv.method == "lsa_small")].iloc[0]
    assert (lsa_body.paper_l2_mm, lsa_body.paper_dataset) == (3.679, "DFAUST")
    assert csv.device.iloc[0] == "cpu (2 threads)"
    md = (tmp_path / "table1.md").read_text()
    _check_markdown(md)
    assert "quick profile, procedural data" in md
    assert "paper (COMA, RTX 2080Ti)" in md and "paper (DFAUST, RTX 2080Ti)" in md
    assert paper.CITATION in md
    tex = (tmp_path / "table1.tex").read_text()
    _check_latex(tex)
    assert "paper (COMA, RTX 2080Ti)" in tex and r"\checkmark" in tex


def test_table1_on_the_papers_own_datasets(tmp_path):
    """Runs on COMA / DFAUST (our loaders) sit beside the paper's row for that dataset; npy arrays
    have no paper counterpart; a run without dense ground truth reads n/a, not missing."""
    rng = np.random.default_rng(2)
    runs = []
    for ds in ("coma", "dfaust", "npy"):
        m = _metrics(rng, "sis")
        m.pop("dense_l2_mm")
        m["profile"], m["data"] = "paper", "real"
        runs.append(Run("reconstruction", ds, "sis", f"runs/{ds}", m))
    df = tables.table1_frame(runs)
    assert df.set_index("dataset").paper_l2_mm.to_dict() == pytest.approx({"coma": 0.179, "dfaust": 4.737, "npy": math.nan},
                                                                            nan_ok=True)
    assert df.set_index("dataset").paper_dataset.to_dict() == {"coma": "COMA", "dfaust": "DFAUST", "npy": ""}
    tables.write_table1(df, tmp_path)
    md = (tmp_path / "table1.md").read_text()
    _check_markdown(md)
    assert "## coma (paper: COMA)" in md and "## dfaust (paper: DFAUST)" in md and "## npy (not a dataset of the paper)" in md
    assert "Here on the paper's own dataset (coma = COMA, dfaust = DFAUST)" in md and "No paper values for npy" in md
    assert "synth_face ↔ COMA" not in md
    coma_row = next(line for line in md.splitlines() if line.startswith("| SIS") and "0.179" in line)
    assert coma_row.count("n/a") >= 2 and "missing" not in coma_row          # dense decoded / upsampled: n/a
    text = rep.readme_text(tmp_path, ["paper (paper variant)"], datasets=["coma", "synth_body"])
    assert "Our numbers are on coma (the paper's COMA: our split, profile and hardware), synth_body (procedural, " \
           "stands in for DFAUST)" in text
    assert rep.readme_text(tmp_path, ["quick"], datasets=["synth_face"]).count(rep.PROCEDURAL_SENTENCE) == 1


def test_table1_marks_a_method_off_its_parameter_budget(tmp_path):
    """A user's method far from the run's budget gets ‡ and a sentence; on-budget, unrecorded and
    parameter-free rows get neither."""
    rng = np.random.default_rng(3)
    mine = {**_metrics(rng, "mine"), "decoder_params": 3_900, "budget_target": 47_250, "budget_count": "decoder"}
    sis = {**_metrics(rng, "sis"), "decoder_params": 46_861, "budget_target": 47_250, "budget_count": "decoder"}
    tot = {**_metrics(rng, "tdeform"), "total_params": 47_300, "budget_target": 47_250, "budget_count": "total"}
    bci = {**_metrics(rng, "bci"), "decoder_params": 0, "total_params": 0, "budget_target": 47_250}
    old = _metrics(rng, "lsa_small")                  # a run from before budget_target was recorded
    runs = [Run("reconstruction", "synth_face", m, f"runs/{m}", x)
            for m, x in (("mine", mine), ("sis", sis), ("tdeform", tot), ("bci", bci), ("lsa_small", old))]
    df = tables.table1_frame(runs).set_index("method")
    assert df.loc["mine", "budget_deviation_pct"] == pytest.approx(100 * (3_900 - 47_250) / 47_250)
    assert abs(df.loc["sis", "budget_deviation_pct"]) < 1 and abs(df.loc["tdeform", "budget_deviation_pct"]) < 1
    assert math.isnan(df.loc["bci", "budget_deviation_pct"]) and math.isnan(df.loc["lsa_small", "budget_deviation_pct"])
    tables.write_table1(df.reset_index(), tmp_path)
    md = (tmp_path / "table1.md").read_text()
    _check_markdown(md)
    assert "**Off the parameter budget (‡, beyond ±1 %):** mine on synth_face (-91.7 % of 47,250)" in md
    assert [line.split("|")[1].strip() for line in md.splitlines() if "‡" in line and line.startswith("|")] == ["mine ‡"]


def test_paper_table_matches_spec():
    assert len(paper.TABLE1) == 8
    coma = {r.method: r for r in paper.TABLE1 if r.dataset == "COMA"}
    assert coma["feastnet"].time_s == 9.969 and coma["tdeform"].l2_mm == 0.946 and coma["tdeform"].continuous
    dfaust = {r.method: r for r in paper.TABLE1 if r.dataset == "DFAUST"}
    assert dfaust["tdeform"].params == 549_000 and dfaust["sis"].time_s == 3.273 and not dfaust["feastnet"].continuous
    assert "arXiv:2301.04695" in paper.CITATION


def test_super_resolution_table(tmp_path):
    rng = np.random.default_rng(2)
    runs = [Run("super_resolution", ds, m, "x", _metrics(rng, m, "super_resolution"))
            for ds in DATASETS for m in tables.SR_METHODS]
    df = tables.super_resolution_frame(runs)
    tables.write_super_resolution(df, tmp_path)
    csv = pd.read_csv(tmp_path / "super_resolution.csv")
    assert list(csv.columns[:4]) == ["dataset", "method", "points", "l2_mm"]
    assert len(csv) == 2 * 3 * 3
    assert sorted(csv.points.unique()) == [500, 1000, 1500]
    assert np.isfinite(csv.l2_mm).all()
    _check_markdown((tmp_path / "super_resolution.md").read_text())
    _check_latex((tmp_path / "super_resolution.tex").read_text())


def test_sr_point_value_object_form():
    m = {"l2_mm_by_points": {"500": {"mean": 1.0, "per_mesh": [0.9, 1.1, 1.0]}}}
    mean, ci = tables.sr_point_value(m, "500")
    assert mean == 1.0 and ci > 0


def test_ci95():
    assert math.isnan(tables.ci95([1.0]))
    x = np.random.default_rng(0).normal(1.0, 0.1, 1000)
    assert abs(tables.ci95(x) - 1.96 * 0.1 / math.sqrt(1000)) < 0.002


def test_quality_table_flattens(tmp_path):
    q = {"synth_face": [{"part": 0, "name": "component0", "vertices": 420, "fill_vertices": 132, "flips": 0,
                         "angle_error_mean": 3.2, "method": "choi+centre", "seconds": 1.9, "per_face": [1, 2]}],
         "synth_body": {"parts": [{"part": 0, "name": "head", "vertices": 80, "flips": 0,
                                   "angle_error": {"mean": 1.0, "p99": 5.0}}]}}
    df = tables.quality_frame(q)
    assert list(df.columns[:3]) == ["dataset", "part", "name"]
    assert "angle_error_p99" in df.columns and "per_face" not in df.columns
    tables.write_quality(df, tmp_path)
    _check_markdown((tmp_path / "parameterization_quality.md").read_text())


# -- sweeps -----------------------------------------------------------------------------------
def _fake_sweep(root: Path, with_overrides: bool = True) -> Path:
    sweep = root / "runs" / "sweeps" / "sweep_sis_lr_latent" / "quick"
    for i, (lr, latent) in enumerate([(1e-3, 32), (1e-3, 64), (3e-4, 32), (3e-4, 64)]):
        job = sweep / str(i)
        (job / ".hydra").mkdir(parents=True)
        if with_overrides:
            (job / ".hydra/overrides.yaml").write_text(yaml.safe_dump(
                [f"train.lr={lr}", f"method.latent={latent}", "+experiment=sweep_sis_lr_latent", f"hydra.job.num={i}"]))
        else:
            (job / ".hydra/config.yaml").write_text(yaml.safe_dump(
                {"seed": 2, "train": {"lr": lr, "epochs": 8}, "method": {"latent": latent, "name": "sis"}}))
        (job / "dvclive").mkdir()           # each trained job logs its curves: not a sweep of its own
        (job / "dvclive" / "metrics.json").write_text(json.dumps({"val_l2_mm": 1.0}))
        (job / "checkpoints").mkdir()
        if i != 3:  # job 3 still running
            (job / "metrics.json").write_text(json.dumps({"l2_mm_mean": lr * 1000 + 1 / latent, "l2_mm_per_mesh": [1, 2],
                                                          "test_set_inference_s": 0.1, "profile": "quick"}))
    return sweep


@pytest.mark.parametrize("with_overrides", [True, False])
def test_sweep_aggregate(tmp_path, with_overrides):
    sweep = _fake_sweep(tmp_path, with_overrides)
    df, swept = tables.sweep_frame(sweep)
    assert len(df) == 4
    assert set(swept) == {"train.lr", "method.latent"}
    assert {"train.lr", "method.latent", "l2_mm_mean", "status", "job"} <= set(df.columns)
    assert "hydra.job.num" not in df.columns
    assert list(df.status) == ["ok", "ok", "ok", "missing"]
    assert df.loc[1, "method.latent"] == 64 and df.loc[2, "train.lr"] == 3e-4
    if not with_overrides:
        assert "train.epochs" not in df.columns  # constant keys of config.yaml are not "swept"


def test_report_sweeps_files(tmp_path):
    _fake_sweep(tmp_path)
    written = rep.report_sweeps(tmp_path / "runs" / "sweeps", tmp_path / "results")
    names = sorted(p.relative_to(tmp_path / "results").as_posix() for p in written)
    assert names == ["plots/sweep_sis_lr_latent_quick.pdf", "plots/sweep_sis_lr_latent_quick.png",
                     "tables/sweep_sis_lr_latent_quick.csv"]
    for p in written:
        assert p.stat().st_size > 0
    csv = pd.read_csv(tmp_path / "results/tables/sweep_sis_lr_latent_quick.csv")
    assert len(csv) == 4 and csv.sweep.iloc[0] == "sis_lr_latent_quick"


def test_report_sweeps_none_found(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(rep.UserError, match="no sweep folders"):
        rep.report_sweeps(tmp_path / "empty", tmp_path / "results")


def test_multi_seed_runs_report_both_cis():
    """seeds=[..] runs: the over-meshes CI (of the seed-averaged per-mesh errors) and, beside it, the
    over-seeds CI; one seed: the over-seeds CI is n/a (NaN in the CSV, 'n/a' in Markdown), never a number."""
    from benchmarks.tables import Run, ci95, fmt_seeds_ci, super_resolution_frame, table1_frame

    m = {"l2_mm_mean": 1.0, "l2_mm_mean_ci95": 0.25, "l2_mm_per_mesh": [0.5, 1.5, 1.0], "seeds": [2, 3, 4],
         "continuous": True, "decoder_params": 10, "test_set_inference_s": 0.1,
         "l2_mm_by_points": {"500": 2.0, "1000": 1.0, "1500": 0.5},
         "l2_mm_per_mesh_by_points": {"500": [1.0, 3.0], "1000": [0.5, 1.5], "1500": [0.25, 0.75]},
         "l2_mm_by_points_ci95": {"500": 0.3, "1000": 0.2, "1500": 0.1}}
    t1 = table1_frame([Run("reconstruction", "synth_face", "sis", "r", m)])
    assert t1.l2_mm_ci95_seeds.iloc[0] == 0.25 and t1.n_seeds.iloc[0] == 3
    assert t1.l2_mm_ci95.iloc[0] == pytest.approx(ci95([0.5, 1.5, 1.0]))
    sr = super_resolution_frame([Run("super_resolution", "synth_face", "sis_local", "r", m)])
    assert list(sr.l2_mm_ci95_seeds) == [0.3, 0.2, 0.1]
    assert sr.l2_mm_ci95.iloc[0] == pytest.approx(ci95([1.0, 3.0]))
    one = dict(m, seeds=None, seed=2, l2_mm_mean_ci95=None, l2_mm_by_points_ci95={"500": None, "1000": None, "1500": None})
    t1 = table1_frame([Run("reconstruction", "synth_face", "sis", "r", one)])
    assert np.isnan(t1.l2_mm_ci95_seeds.iloc[0]) and t1.n_seeds.iloc[0] == 1
    assert fmt_seeds_ci(t1.l2_mm_ci95_seeds.iloc[0], 1) == "n/a (1 seed)"
    assert fmt_seeds_ci(0.25, 3) == "± 0.250 (3 seeds)"


def test_sweep_job_statuses(tmp_path):
    """failed (run.json or the job's outcome file: its error beside it), incomplete (run.json says
    running, no metrics), missing (nothing says), ok; a job that failed before anything but its
    outcome file was written is listed with its overrides."""
    sweep = tmp_path / "sweep"
    jobs = {}
    for i in range(5):
        jobs[i] = sweep / str(i)
        if i != 4:
            (jobs[i] / ".hydra").mkdir(parents=True)
            (jobs[i] / ".hydra/overrides.yaml").write_text(yaml.safe_dump([f"train.lr=0.00{i + 1}", "profile=test"]))
    (jobs[0] / "metrics.json").write_text(json.dumps({"l2_mm_mean": 1.0, "profile": "test"}))
    (jobs[0] / "run.json").write_text(json.dumps({"status": "finished"}))
    (jobs[1] / "run.json").write_text(json.dumps({"status": "failed", "error": "TrainingDiverged: training diverged"}))
    (jobs[2] / "run.json").write_text(json.dumps({"status": "running"}))
    jobs[4].mkdir()
    (jobs[4] / "job_outcome.json").write_text(json.dumps(
        {"job": 4, "status": "failed", "error": "data missing", "overrides": ["train.lr=0.005", "profile=test"]}))
    df, swept = tables.sweep_frame(sweep)
    assert list(df.job) == ["0", "1", "2", "3", "4"] and swept == ["train.lr"]
    assert list(df.status) == ["ok", "failed", "incomplete", "missing", "failed"]
    assert df.error[1] == "TrainingDiverged: training diverged" and df.error[4] == "data missing"
    assert df["train.lr"][4] == 0.005 and df.error.isna()[[0, 2, 3]].all()
    assert list(df.columns[-3:]) == ["profile", "status", "error"]
    assert rep.find_sweeps(tmp_path) == [sweep]


def test_profile_label_names_the_data_the_runs_saw():
    """A report over procedural and real runs says both (it said `real data` for the procedural ones too)."""
    from benchmarks.tables import profile_label

    both = pd.DataFrame({"profile": ["quick"] * 3, "dataset": ["synth_face", "coma", "coma"]})
    assert profile_label(both) == "quick profile, real and procedural data"
    assert profile_label(both[:1]) == "quick profile, procedural data"
    assert profile_label(pd.DataFrame({"profile": ["paper"], "dataset": ["dfaust"]})) == "paper profile, real data"


def test_paper_cells_say_dash_where_the_paper_has_no_value():
    """A method or dataset of the user's own has no paper value: `–`, not `missing` (which is for our runs)."""
    from benchmarks.tables import fmt_paper

    assert fmt_paper(float("nan")) == "–" and fmt_paper(None, params=True) == "–"
    assert fmt_paper(0.179) == "0.179" and fmt_paper(378000, params=True) == "378K"
