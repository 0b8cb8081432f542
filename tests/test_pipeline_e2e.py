"""End to end on the `test` profile with the real code (no stand-ins): both procedural datasets
at size tiny → prepare → parameterize → hierarchy → every (dataset × method × task) run of the
DVC matrix → report; both tables must have all their rows with finite numbers.

In-process (Hydra compose API) because 14 training runs in subprocesses would cost ~5 s of imports
each; the DVC wiring itself is covered by tests/test_dvc.py.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch

from bench_helpers import compose_cfg
from benchmarks import layout
from benchmarks.report import load_matrix, report
from benchmarks.train import train
from data_pipelines import hierarchy, parameterize
from data_pipelines.prepare import prepare
from data_pipelines.prepared import load_prepared

pytestmark = pytest.mark.slow


@pytest.fixture
def single_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny tensors: threads only add overhead on a shared 2-core machine
    yield
    torch.set_num_threads(n)


def test_test_profile_pipeline_fills_both_tables(tmp_path, single_thread):
    matrix = load_matrix()
    data, runs, results = tmp_path / "data", tmp_path / "runs", tmp_path / "results"
    for ds in matrix["datasets"]:
        cfg = compose_cfg([f"dataset={ds}", "profile=test", f"paths.data={data}"])
        prepared = prepare(cfg)
        p = load_prepared(prepared)
        template = prepared / "template.ply"
        parameterize.run({"mesh": str(template), "out": str(cfg.paths.sphere),
                          "labels": str(prepared / "labels.npy") if p.labels is not None else None,
                          "part_names": p.part_names or None})
        hierarchy.run(str(template), str(cfg.paths.hierarchy))
        for task, key in (("reconstruction", "reconstruction_methods"), ("super_resolution", "super_resolution_methods")):
            for m in matrix[key]:
                run_cfg = compose_cfg([f"dataset={ds}", f"method={m}", f"task={task}", "profile=test",
                                       f"paths.data={data}"], out_dir=layout.run_dir(runs, "test", ds, "tiny", task, m))
                metrics = train(run_cfg)
                assert math.isfinite(metrics["l2_mm_mean"]), (ds, m)

    # params tables are not part of this check (count_params stage); the two paper tables are
    report(runs, results, data_root=data, size="tiny", strict=False)
    t1 = pd.read_csv(results / "tables" / "table1.csv")
    assert len(t1) == len(matrix["datasets"]) * len(matrix["reconstruction_methods"])
    assert set(t1.method) == set(matrix["reconstruction_methods"])
    for col in ("l2_mm", "time_s", "params", "paper_l2_mm", "paper_time_s", "paper_params", "dense_upsampled_l2_mm"):
        assert np.isfinite(t1[col].astype(float)).all(), col
    cont = t1[t1.continuous.astype(bool)]
    assert np.isfinite(cont.dense_l2_mm.astype(float)).all() and (cont.dense_mode == "decoded").all()

    sr = pd.read_csv(results / "tables" / "super_resolution.csv")
    assert len(sr) == len(matrix["datasets"]) * len(matrix["super_resolution_methods"]) * 3
    assert sorted(set(sr.points.astype(int))) == [500, 1000, 1500]
    assert np.isfinite(sr.l2_mm.astype(float)).all()
    assert np.isfinite(sr.l2_mm_ci95.astype(float)).all()            # over test meshes
    pp = pd.read_csv(results / "tables" / "per_part.csv")
    n_runs = len(matrix["datasets"]) * (len(matrix["reconstruction_methods"]) + len(matrix["super_resolution_methods"]))
    assert len(pp.groupby(["dataset", "task", "method"])) == n_runs
    assert set(pp[pp.dataset == "synth_face"].part) == {"head", "left_eye", "right_eye"}
    assert np.isfinite(pp.l2_mm.astype(float)).all()
    for ext in ("png", "pdf"):
        for name in ("super_resolution", "ablation", "qualitative", "spherical"):
            assert (results / "plots" / f"{name}.{ext}").stat().st_size > 0
    # issue 10: paired comparisons of the paper's pairs, claims with verdicts, learning curves
    comp = pd.read_csv(results / "tables" / "comparisons.csv")
    n_ds = len(matrix["datasets"])
    assert len(comp) == n_ds * (6 + 2 * 3)           # 3 L2 + 3 time pairs; 2 SR pairs × 3 point counts
    assert set(comp[comp.metric == "l2_mm"].verdict) <= {"A better", "B better", "no significant difference"}
    # profile=test times 3 repeats: too few for a timing verdict (benchmarks/comparisons.py MIN_TIMING_REPEATS)
    assert set(comp[comp.metric == "time_s"].verdict) == {"n/a: 3 timing repeats (seeds × eval.timing_repeats), fewer than 5"}
    assert (comp.n_seeds == 1).all() and comp.seed_ci95.isna().all()     # one seed: over-seeds CI n/a
    assert (comp[comp.task == "super_resolution"].n_subsets == 4).all()
    claims = pd.read_csv(results / "claims.csv")
    assert list(claims.claim) == [f"C{i}" for i in range(1, 8)]
    assert all(v.startswith("inconclusive: single seed") for v in claims.verdict)
    assert (results / "plots" / "learning_curves.png").stat().st_size > 0
