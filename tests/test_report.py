"""benchmarks.report end to end on fake runs: every results/ file is written and well-formed."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from benchmarks import layout
from benchmarks import report as rep
from benchmarks import tables
from data_pipelines.errors import UserError
from data_pipelines.mesh_io import save_json, write_ply

MATRIX = rep.load_matrix()


def _capsule(n_ring: int = 24, n_h: int = 16, height: float = 0.3, radius: float = 0.08):
    """A closed, outward-oriented y-up test surface (a stretched UV sphere) in metres."""
    import trimesh

    m = trimesh.creation.uv_sphere(radius=1.0, count=[n_h, n_ring])
    V = np.asarray(m.vertices) * [radius, radius, radius]
    V = V[:, [0, 2, 1]] * [1, 1, -1]  # z-up → y-up (keeps orientation)
    V[:, 1] *= height / (2 * radius)
    return V, np.asarray(m.faces, dtype=np.int64)


def fake_metrics(task: str, method: str, rng: np.random.Generator, n_test: int = 20) -> dict:
    per_mesh = (0.5 + rng.random(n_test)).tolist()
    m = {
        "l2_mm_mean": float(np.mean(per_mesh)), "l2_mm_median": float(np.median(per_mesh)),
        "l2_mm_std": float(np.std(per_mesh)), "l2_mm_per_mesh": per_mesh,
        "decoder_params": 47_000 + int(rng.integers(0, 500)), "total_params": 150_000,
        "continuous": method in ("sis", "tdeform", "sis_local", "sis_wo_fusion", "bci"),
        "train_s": 12.0, "test_set_inference_s": 0.2 + rng.random(), "profile": "quick",
        "data": {"name": "synth", "size": "small"},
    }
    if method in ("sis", "tdeform"):
        m["dense_l2_mm"] = float(np.mean(per_mesh)) * 1.1
    if task == "super_resolution":
        base = {"sis_local": 0.6, "sis_wo_fusion": 0.8, "bci": 1.5}[method]
        m["l2_mm_by_points"] = {p: base * (1000 / int(p)) ** 0.5 for p in ("500", "1000", "1500")}
        m["l2_mm_per_mesh_by_points"] = {p: (v * (0.8 + 0.4 * rng.random(n_test))).tolist()
                                         for p, v in m["l2_mm_by_points"].items()}
        m["sr_inputs"] = {"draw": "per_mesh", "seed": 2, "repeats": 4, "noise_mm": 0.0}
        m["points"] = {"500": 51, "1000": 101, "1500": 151}      # the scaled counts train records
    m.update({"task": task, "method": method, "seed": 2, "n_test": n_test, "size": "small",
              "converged": None if method == "bci" else bool(rng.random() < 0.5)})
    return m


def fake_run_dir(runs: Path, task: str, dataset: str, method: str, profile: str = "quick", size: str = "small") -> Path:
    return layout.run_dir(runs, profile, dataset, size, task, method, seed=2)


def make_fake_runs(runs: Path, data: Path | None = None, size: str = "small", skip=(), seed: int = 0,
                   profile: str = "quick") -> None:
    """Write fake run folders (metrics.json with the labels train writes, qualitative.npz) in the
    layout of benchmarks/layout.py, and optionally fake sphere/template data."""
    rng = np.random.default_rng(seed)
    V, F = _capsule()
    for task, methods in (("reconstruction", MATRIX["reconstruction_methods"]),
                          ("super_resolution", MATRIX["super_resolution_methods"])):
        for ds in MATRIX["datasets"]:
            for method in methods:
                if (task, ds, method) in skip:
                    continue
                d = fake_run_dir(runs, task, ds, method, profile, size)
                m = fake_metrics(task, method, rng)
                m.update(dataset=ds, size=size, method=method, task=task, profile=profile, seed=2)
                save_json(d / "metrics.json", m)
                if task == "super_resolution":
                    amp = {"sis_local": 0.0005, "sis_wo_fusion": 0.0008, "bci": 0.002}[method]
                    noise = amp * np.sin(V[:, 1:2] * 40 + np.arange(3)) * rng.random((len(V), 1))
                    np.savez(d / "qualitative.npz", pred=(V + noise).astype(np.float32), target=V.astype(np.float32),
                             faces=F, index=np.int64(0), points=np.int64(1000))
    for ds in MATRIX["datasets"]:
        if ("params", ds, None) in skip:
            continue
        save_json(layout.params_dir(runs, profile, ds, size) / "params.json", [
            {"method": m, "decoder_params": 47_200 + i, "total_params": 150_000, "target": None if m == "bci" else 47_250,
             "continuous": m != "lsa_small", "count": "decoder", "within_tolerance": None if m == "bci" else True,
             "widths": {"width": 64}}
            for i, m in enumerate(["sis", "sis_local", "sis_wo_fusion", "lsa_small", "feastnet", "tdeform", "bci"])])
    if data is not None:
        for ds in MATRIX["datasets"]:
            write_ply(data / "prepared" / f"{ds}-{size}" / "template.ply", V, F)
            sph = V / np.linalg.norm(V, axis=1, keepdims=True)
            part = (V[:, 1] > 0.1).astype(np.int64)  # two parts: the larger is part 0
            out = data / "sphere" / f"{ds}-{size}"
            out.mkdir(parents=True, exist_ok=True)
            np.savez(out / "sphere.npz", part=part, sphere=sph, theta_phi=np.zeros((len(V), 2)))
            save_json(out / "quality.json", [
                {"part": 0, "name": "body", "vertices": int((part == 0).sum()), "faces": 100, "flips": 0,
                 "angle_error_deg": {"mean": 1.2, "median": 0.9, "p99": 6.0}, "method": "choi_lam_lui",
                 "seconds": 0.4},
                {"part": 1, "name": "head", "vertices": int((part == 1).sum()), "faces": 50, "flips": 0,
                 "angle_error_deg": {"mean": 0.8, "median": 0.5, "p99": 3.0}, "method": "choi_lam_lui",
                 "seconds": 0.1},
            ])


@pytest.fixture(scope="module")
def full_report(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    make_fake_runs(root / "runs", root / "data")
    written = rep.report(root / "runs", root / "results", data_root=root / "data", size="small")
    return root, written


def test_report_writes_every_file(full_report):
    root, written = full_report
    res = root / "results"
    expected = [f"tables/table1.{e}" for e in ("csv", "md", "tex")] + \
        [f"tables/super_resolution.{e}" for e in ("csv", "md", "tex")] + \
        ["tables/parameterization_quality.csv", "tables/parameterization_quality.md", "README.md",
         "tables/params.csv", "tables/params.md"] + \
        [f"plots/{n}.{e}" for n in ("super_resolution", "ablation", "qualitative", "spherical", "learning_curves")
         for e in ("png", "pdf")] + \
        ["tables/comparisons.csv", "tables/comparisons.md", "claims.csv", "claims.md"]
    for rel in expected:
        assert (res / rel) in written, rel
        assert (res / rel).stat().st_size > 0, rel
    pngs = [p for p in written if p.suffix == ".png"]
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(res.rglob("*.tmp")), "temporary files left behind"


def test_a_late_failure_leaves_the_previous_results_as_they_were(tmp_path, monkeypatch):
    """All or nothing: a report that fails after the tables are made (here the spherical figure, one
    of the last files) changes no file of the previous results and leaves no staging folder."""
    make_fake_runs(tmp_path / "runs", tmp_path / "data")
    res = tmp_path / "results"
    rep.report(tmp_path / "runs", res, data_root=tmp_path / "data", size="small")
    before = {p: p.read_bytes() for p in res.rglob("*") if p.is_file()}
    path = fake_run_dir(tmp_path / "runs", "reconstruction", "synth_face", "sis") / "metrics.json"
    m = json.loads(path.read_text())
    m["l2_mm_mean"] += 1.0                         # the next table1 would differ
    path.write_text(json.dumps(m))

    def broken(*a, **k):
        raise UserError("spherical figure: simulated failure")

    monkeypatch.setattr(rep.plots, "plot_spherical", broken)
    with pytest.raises(UserError, match="simulated failure"):
        rep.report(tmp_path / "runs", res, data_root=tmp_path / "data", size="small")
    assert {p: p.read_bytes() for p in res.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "results", "runs"]


def test_quality_table(full_report):
    root, _ = full_report
    df = pd.read_csv(root / "results/tables/parameterization_quality.csv")
    assert list(df.columns[:3]) == ["dataset", "part", "name"]
    assert len(df) == 2 * len(MATRIX["datasets"])
    assert "angle_error_deg_p99" in df.columns


def test_quality_table_names_its_profile_and_maps(full_report):
    root, _ = full_report
    md = (root / "results/tables/parameterization_quality.md").read_text()
    assert "**quick profile**; maps from `" in md and "sphere/synth_face-small/quality.json`" in md


def test_tables_name_the_published_copy_of_each_run(tmp_path, no_figures):
    """`published` (Table I, super-resolution) and `a_published`/`b_published` (comparisons) name the
    copy in git of each run folder read: the train stage's copy under <results>/runs/<task>/<dataset>/
    <method> when its metrics.json is the run's byte for byte, '' when there is none (or it differs), the
    folder itself for a report regenerated from the published runs. The README says which profile."""
    make_fake_runs(tmp_path / "runs", profile="study")
    res = tmp_path / "results"
    for task, ds, method in (("reconstruction", "synth_face", "sis"), ("reconstruction", "synth_face", "lsa_small"),
                             ("super_resolution", "synth_body", "sis_local")):
        src = fake_run_dir(tmp_path / "runs", task, ds, method, "study") / "metrics.json"
        dst = res / "runs" / task / ds / method / "metrics.json"
        dst.parent.mkdir(parents=True)
        dst.write_bytes(src.read_bytes() if method != "lsa_small" else src.read_bytes() + b" ")
    rep.report(tmp_path / "runs", res)
    t1 = pd.read_csv(res / "tables/table1.csv", keep_default_na=False).set_index(["dataset", "method"])
    assert t1.loc[("synth_face", "sis"), "published"] == str(res / "runs/reconstruction/synth_face/sis")
    assert t1.loc[("synth_face", "lsa_small"), "published"] == ""          # differs from the run: not its copy
    assert t1.loc[("synth_body", "sis"), "published"] == ""                 # never published
    sr = pd.read_csv(res / "tables/super_resolution.csv", keep_default_na=False)
    assert set(sr[(sr.dataset == "synth_body") & (sr.method == "sis_local")]["published"]) == {
        str(res / "runs/super_resolution/synth_body/sis_local")}
    comp = pd.read_csv(res / "tables/comparisons.csv", keep_default_na=False)
    row = comp[(comp.dataset == "synth_face") & (comp.a == "sis") & (comp.b == "lsa_small")].iloc[0]
    assert (row.a_published, row.b_published) == (str(res / "runs/reconstruction/synth_face/sis"), "")
    readme = (res / "README.md").read_text()
    assert "This folder holds the **study** profile's results" in readme
    assert "runs/sphere_map/" not in readme and "plots/dataset_<name>.png" not in readme   # no such files here
    # regenerated from the published layout (<results>/runs/<task>/<dataset>/<method>, as publish_metrics
    # writes it) into another folder: each run names itself
    local, pub = tmp_path / "local", tmp_path / "pub"
    make_fake_runs(local, profile="quick")
    for m in local.glob("quick/*-small/*/*/seed2/metrics.json"):
        task, method, ds = m.parts[-4], m.parts[-3], m.parts[-5].rsplit("-", 1)[0]
        for name in ("metrics.json", "qualitative.npz"):
            if (m.parent / name).is_file():
                (pub / "runs" / task / ds / method).mkdir(parents=True, exist_ok=True)
                (pub / "runs" / task / ds / method / name).write_bytes((m.parent / name).read_bytes())
    for prm in local.glob("quick/*/params/params.json"):
        (pub / "runs" / prm.parts[-3] / "params").mkdir(parents=True)
        (pub / "runs" / prm.parts[-3] / "params" / "params.json").write_bytes(prm.read_bytes())
    rep.report(pub / "runs", tmp_path / "regenerated")
    t1 = pd.read_csv(tmp_path / "regenerated/tables/table1.csv", keep_default_na=False)
    assert len(t1) == 8 and (t1["published"] == t1["run_dir"]).all()
    assert "This folder is the quick profile's" in (tmp_path / "regenerated/README.md").read_text()


def test_super_resolution_table_gives_the_points_the_sampler_draws(full_report):
    """metrics.json `points` is the scaled count passed to the sampler; its per-part rounding
    (max(4, round(n·|part|/V))) decides what the model gets: the table says both, from the sphere map."""
    root, _ = full_report
    with np.load(root / "data/sphere/synth_face-small/sphere.npz") as z:
        part = z["part"]
    sizes = np.bincount(part)
    want = {n: int(np.minimum(np.maximum(np.floor(n * sizes / len(part) + 0.5), 4), sizes).sum()) for n in (51, 101, 151)}
    df = pd.read_csv(root / "results/tables/super_resolution.csv")
    face = df[(df.dataset == "synth_face") & (df.method == "sis_local")].sort_values("points")
    assert face["points_scaled"].tolist() == [51, 101, 151]
    assert face["points_drawn"].tolist() == [want[51], want[101], want[151]]
    md = (root / "results/tables/super_resolution.md").read_text()
    assert f"synth_face {want[51]} / {want[101]} / {want[151]} (scaled 51 / 101 / 151)" in md


def test_missing_runs_error_names_folders(tmp_path):
    make_fake_runs(tmp_path / "runs", skip={("reconstruction", "synth_body", "feastnet"),
                                            ("super_resolution", "synth_face", "bci")})
    with pytest.raises(UserError) as err:
        rep.report(tmp_path / "runs", tmp_path / "results")
    assert str(layout.method_dir(tmp_path / "runs", "quick", "synth_body", "small", "reconstruction", "feastnet")) in str(err.value)
    assert not (tmp_path / "results" / "tables" / "table1.csv").exists()


@pytest.fixture
def no_figures(monkeypatch):
    """Skip rendering (tables-only tests): save_figure closes the figure and writes nothing."""
    import matplotlib.pyplot as plt

    monkeypatch.setattr(rep.plots, "save_figure", lambda fig, stem: (plt.close(fig), [])[1])


def test_allow_missing_marks_rows(tmp_path, no_figures):
    make_fake_runs(tmp_path / "runs", skip={("reconstruction", "synth_body", "feastnet"),
                                            ("super_resolution", "synth_face", "bci")})
    rep.report(tmp_path / "runs", tmp_path / "results", strict=False)
    t1 = pd.read_csv(tmp_path / "results/tables/table1.csv")
    row = t1[(t1.dataset == "synth_body") & (t1.method == "feastnet")].iloc[0]
    assert row.status == "missing" and np.isnan(row.l2_mm)
    assert "missing" in (tmp_path / "results/tables/table1.md").read_text()
    sr = pd.read_csv(tmp_path / "results/tables/super_resolution.csv")
    assert (sr[(sr.dataset == "synth_face") & (sr.method == "bci")].status == "missing").all()


def test_a_report_of_one_task_only(tmp_path, no_figures):
    """Only reconstruction runs (or only super-resolution ones): the other task's tables are empty,
    no traceback (a root of one's own runs)."""
    sr_only = {("super_resolution", ds, m) for ds in MATRIX["datasets"] for m in MATRIX["super_resolution_methods"]}
    make_fake_runs(tmp_path / "runs", skip=sr_only)
    rep.report(tmp_path / "runs", tmp_path / "results", strict=False)
    assert len(pd.read_csv(tmp_path / "results/tables/table1.csv")) > 0
    rec_only = {("reconstruction", ds, m) for ds in MATRIX["datasets"] for m in MATRIX["reconstruction_methods"]}
    make_fake_runs(tmp_path / "runs2", skip=rec_only)
    rep.report(tmp_path / "runs2", tmp_path / "results2", strict=False)
    assert len(pd.read_csv(tmp_path / "results2/tables/super_resolution.csv")) > 0


def test_data_of_other_parts_than_the_runs_is_an_error(tmp_path, no_figures):
    """--data whose sphere map has another part count than the runs were scored on (the paper
    variant's 6-part body under 10-part reference runs) is refused, naming both."""
    make_fake_runs(tmp_path / "runs", tmp_path / "data")
    m_path = next(p for p in sorted((tmp_path / "runs").rglob("metrics.json"))
                  if "super_resolution" in p.parts and "synth_body" in str(p) and "sis_local" in p.parts)
    m = json.loads(m_path.read_text())
    m.update(l2_mm_by_part={f"p{i}": 1.0 for i in range(10)}, variant="reference")
    save_json(m_path, m)
    with pytest.raises(UserError, match=r"has 2 parts .* scored on 10 parts.*data/reference"):
        rep.report(tmp_path / "runs", tmp_path / "results", data_root=tmp_path / "data", size="small")


def test_device_column_of_a_multi_seed_run_comes_from_its_seeds(tmp_path):
    seeds = tmp_path / "sis"
    for s in (2, 3):
        save_json(seeds / f"seed{s}" / "timing.json", {"environment": {"device": "cpu", "threads": 2}})
    t = rep.run_timing(seeds, {"seeds": [2, 3]})
    assert tables.device_name({}, t) == "cpu (2 threads)"
    save_json(seeds / "seed3" / "timing.json", {"environment": {"device": "cuda", "cuda_device": "H100"}})
    assert tables.device_name({}, rep.run_timing(seeds, {"seeds": [2, 3]})) == "mixed: cpu (2 threads) / H100"


def test_params_table(full_report):
    root, _ = full_report
    df = pd.read_csv(root / "results/tables/params.csv")
    assert len(df) == 7 * len(MATRIX["datasets"])
    sis = df[(df.dataset == "synth_face") & (df.method == "sis")].iloc[0]
    assert sis.decoder_params == 47_200 and abs(sis.deviation_pct - 100 * (47_200 - 47_250) / 47_250) < 1e-9
    md = (root / "results/tables/params.md").read_text()
    assert "quick profile" in md and "| synth_face | BCI |" in md


def test_missing_params_is_an_error(tmp_path):
    make_fake_runs(tmp_path / "runs", skip={("params", "synth_body", None)})
    with pytest.raises(UserError, match="synth_body-small/params/params.json"):
        rep.report(tmp_path / "runs", tmp_path / "results")


def test_bad_metrics_field_named(tmp_path):
    make_fake_runs(tmp_path / "runs")
    path = fake_run_dir(tmp_path / "runs", "reconstruction", "synth_face", "sis") / "metrics.json"
    m = json.loads(path.read_text())
    del m["decoder_params"]
    path.write_text(json.dumps(m))
    with pytest.raises(UserError, match="decoder_params"):
        rep.report(tmp_path / "runs", tmp_path / "results")


def test_cli(tmp_path, capsys, no_figures):
    make_fake_runs(tmp_path / "runs")
    written = rep.main(["--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "res")])
    out = capsys.readouterr().out.splitlines()
    assert [Path(p) for p in out] == written
    assert (tmp_path / "res/tables/table1.md").is_file()


# --------------------------------------------------------------------------------------------
# run discovery (no matrix): the user's own method, mixed profiles, duplicates, multi-seed
# --------------------------------------------------------------------------------------------
def test_discover_runs_reads_labels_and_skips_aggregated_seeds(tmp_path):
    make_fake_runs(tmp_path / "runs")
    agg = layout.run_dir(tmp_path / "runs", "quick", "synth_face", "small", "reconstruction", "sis", seeds=[2, 3])
    rng = np.random.default_rng(5)
    for s in (2, 3):   # seed2/ exists already (the one-seed run): a multi-seed run reuses it
        d = agg / f"seed{s}"
        m = fake_metrics("reconstruction", "sis", rng)
        m.update(dataset="synth_face", size="small", method="sis", task="reconstruction", profile="quick", seed=s)
        save_json(d / "metrics.json", m)
    m = fake_metrics("reconstruction", "sis", rng)
    m.update(dataset="synth_face", size="small", method="sis", task="reconstruction", profile="quick", seed=None,
             seeds=[2, 3])
    save_json(agg / "metrics.json", m)
    unfinished = tmp_path / "runs" / ".inprogress" / "quick" / "synth_face-small" / "reconstruction" / "sis-0123" / "seed2"
    save_json(unfinished / "metrics.json", m)        # a DVC-launched multi-seed run half-way: not a run yet
    records = rep.discover_runs(tmp_path / "runs")
    sis = [r for r in records if r.key == ("reconstruction", "synth_face", "sis")]
    assert [(r.seeds, r.seed, r.path) for r in sis] == [((2, 3), None, agg)]
    n = len(MATRIX["datasets"]) * (len(MATRIX["reconstruction_methods"]) + len(MATRIX["super_resolution_methods"]))
    assert len(records) == n
    assert {(r.profile, r.size) for r in records} == {("quick", "small")}


def test_users_own_method_appears_in_table1(tmp_path, no_figures):
    make_fake_runs(tmp_path / "runs")
    rng = np.random.default_rng(1)
    for ds in MATRIX["datasets"]:
        m = fake_metrics("reconstruction", "lsa_small", rng)
        m.update(dataset=ds, size="small", method="mine", task="reconstruction", profile="quick", seed=2)
        save_json(fake_run_dir(tmp_path / "runs", "reconstruction", ds, "mine") / "metrics.json", m)
    rep.report(tmp_path / "runs", tmp_path / "results")
    t1 = pd.read_csv(tmp_path / "results/tables/table1.csv")
    assert list(t1[t1.dataset == "synth_face"].method) == [*MATRIX["reconstruction_methods"], "mine"]
    assert (t1.status == "ok").all()
    # the same root given as runs/<profile>/ works too
    rep.report(tmp_path / "runs" / "quick", tmp_path / "results2")
    assert pd.read_csv(tmp_path / "results2/tables/table1.csv").equals(t1)


def test_mixed_profiles_are_one_clear_error(tmp_path, no_figures):
    make_fake_runs(tmp_path / "runs")
    make_fake_runs(tmp_path / "runs", size="tiny", profile="test")
    with pytest.raises(UserError, match=r"holds runs of 2 profiles \(quick: 14 run\(s\).*test: 14 run\(s\).*--profile"):
        rep.report(tmp_path / "runs", tmp_path / "results")
    assert not (tmp_path / "results").exists()
    rep.report(tmp_path / "runs", tmp_path / "results", profile="test")
    assert set(pd.read_csv(tmp_path / "results/tables/table1.csv").profile) == {"test"}


def test_two_runs_of_one_row_are_an_error(tmp_path):
    make_fake_runs(tmp_path / "runs")
    src = fake_run_dir(tmp_path / "runs", "reconstruction", "synth_face", "sis")
    m = json.loads((src / "metrics.json").read_text())
    m["seed"] = 3
    save_json(src.parent / "seed3" / "metrics.json", m)
    with pytest.raises(UserError, match=r"reconstruction/synth_face/sis: .*seed2 \(size small, seed 2\), .*seed3 "
                                        r"\(size small, seed 3\).*seeds=\[\.\.\.\]"):
        rep.report(tmp_path / "runs", tmp_path / "results")


def test_empty_runs_root_is_an_error(tmp_path):
    (tmp_path / "runs").mkdir()
    with pytest.raises(UserError, match="no runs found"):
        rep.report(tmp_path / "runs", tmp_path / "results")
