"""Paired comparisons, claims and the convergence rule on constructed data where the answer is known."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from benchmarks import claims as C
from benchmarks import comparisons as K
from benchmarks.curves import converged
from data_pipelines.errors import UserError
from data_pipelines.mesh_io import save_json

CFG = K.CompareConfig(bootstrap=2000)


def sr_metrics(per_mesh_by_points, seed=2, repeats=4, **kw):
    m = {"dataset": "synth_face", "size": "small", "profile": "quick", "task": "super_resolution",
         "seed": seed, "n_test": len(next(iter(per_mesh_by_points.values()))),
         "l2_mm_per_mesh_by_points": {p: list(map(float, v)) for p, v in per_mesh_by_points.items()},
         "sr_inputs": {"draw": "per_mesh", "seed": seed, "repeats": repeats, "noise_mm": 0.0},
         "decoder_params": 1000, "converged": True}
    m.update(kw)
    return m


def rec(method, per_seed, path=None, seeds=None):
    """A PairedRun from per-seed metrics dicts (no folder needed)."""
    m0 = per_seed[0]
    seeds = tuple(seeds or [m["seed"] for m in per_seed])
    return K.PairedRun(m0["dataset"], m0["size"], m0["profile"], m0["task"], method, seeds,
                       path or f"runs/{m0['task']}/{m0['dataset']}/{method}", {**m0, "method": method},
                       tuple(per_seed))


def errors(rng, n=60, base=5.0):
    return base + rng.gamma(2.0, 0.5, n)


# ---------------------------------------------------------------------------------------- verdicts
def test_better_by_a_known_margin_is_a_better_and_the_ci_covers_it():
    rng = np.random.default_rng(0)
    b = errors(rng)
    a = b - 1.0 + rng.normal(0, 0.2, len(b))       # A is 1 mm better per mesh, up to noise
    row = K.compare_pair(rec("sis_local", [sr_metrics({"1000": a})]), rec("bci", [sr_metrics({"1000": b})]),
                         "l2_mm", "1000", CFG)
    assert row["verdict"] == K.A_BETTER
    assert row["ci_low"] < -1.0 < row["ci_high"] < 0
    assert row["mean_diff"] == pytest.approx(float(np.mean(a - b)))
    assert row["n_meshes"] == 60 and row["n_seeds"] == 1 and row["n_subsets"] == 4
    assert math.isnan(row["seed_ci95"])                   # one seed: the over-seeds CI is n/a
    # swapped: B better, mirrored interval
    rev = K.compare_pair(rec("bci", [sr_metrics({"1000": b})]), rec("sis_local", [sr_metrics({"1000": a})]),
                         "l2_mm", "1000", CFG)
    assert rev["verdict"] == K.B_BETTER and rev["mean_diff"] == pytest.approx(-row["mean_diff"])


def test_identical_methods_are_no_significant_difference():
    rng = np.random.default_rng(1)
    b = errors(rng)
    row = K.compare_pair(rec("sis_local", [sr_metrics({"1000": b})]), rec("sis_wo_fusion", [sr_metrics({"1000": b})]),
                         "l2_mm", "1000", CFG)
    assert row["verdict"] == K.NO_DIFF and row["mean_diff"] == 0.0 and row["ci_low"] <= 0 <= row["ci_high"]
    # same distribution, independent noise of zero mean: not significant either (seeded bootstrap)
    a = b + rng.normal(0, 0.3, len(b))
    a = a - (a - b).mean()
    row = K.compare_pair(rec("sis_local", [sr_metrics({"1000": a})]), rec("bci", [sr_metrics({"1000": b})]),
                         "l2_mm", "1000", CFG)
    assert row["verdict"] == K.NO_DIFF


def test_pairing_detects_what_an_unpaired_view_cannot():
    """A shared per-mesh difficulty dwarfs a small consistent advantage: the paired CI still finds it."""
    rng = np.random.default_rng(2)
    hard = rng.gamma(1.0, 5.0, 80)                       # per-mesh difficulty, std ≈ 5 mm
    a, b = hard + 1.0, hard + 1.1                        # A 0.1 mm better on every mesh
    row = K.compare_pair(rec("sis_local", [sr_metrics({"500": a})]), rec("bci", [sr_metrics({"500": b})]),
                         "l2_mm", "500", CFG)
    assert row["verdict"] == K.A_BETTER and row["mean_diff"] == pytest.approx(-0.1)


def test_nested_bootstrap_over_seeds_and_the_t_interval():
    rng = np.random.default_rng(3)
    seeds = [2, 3, 4]
    b = [errors(rng) for _ in seeds]
    shift = [-0.5, -0.6, -0.4]
    a = [bs + d + rng.normal(0, 0.1, len(bs)) for bs, d in zip(b, shift)]
    ra = rec("sis_local", [sr_metrics({"1000": x}, seed=s) for x, s in zip(a, seeds)])
    rb = rec("bci", [sr_metrics({"1000": x}, seed=s) for x, s in zip(b, seeds)])
    row = K.compare_pair(ra, rb, "l2_mm", "1000", CFG)
    assert row["n_seeds"] == 3 and row["verdict"] == K.A_BETTER
    per_seed = [float(np.mean(x - y)) for x, y in zip(a, b)]
    assert row["seed_ci95"] == pytest.approx(K.seed_t_halfwidth(per_seed))
    assert math.isfinite(row["seed_ci95"]) and row["seed_ci95"] > 0
    # the nested interval is wider than the meshes-only one of the seed-averaged differences
    mesh_only = K.paired_bootstrap(np.mean([x - y for x, y in zip(a, b)], axis=0)[None], 2000)
    assert (row["ci_high"] - row["ci_low"]) > (mesh_only[2] - mesh_only[1])


def test_bootstrap_is_deterministic():
    D = np.random.default_rng(4).normal(0.1, 1.0, (2, 50))
    assert K.paired_bootstrap(D, 1000, 7) == K.paired_bootstrap(D, 1000, 7)


def _timed(method, path, seconds, repeats):
    base = {"dataset": "synth_face", "size": "small", "profile": "quick", "task": "reconstruction", "seed": 2,
            "n_test": 10, "l2_mm_per_mesh": [1.0] * 10, "test_set_inference_s": seconds}
    return K.PairedRun("synth_face", "small", "quick", "reconstruction", method, (2,), path, base, (base,),
                       ({"inference": {"repeats_s": repeats}},))


def test_timing_comparison_uses_the_repeats():
    a = _timed("sis", "a", 1.0, [0.99, 1.0, 1.01, 0.98, 1.02])
    b = _timed("tdeform", "b", 2.0, [1.98, 2.0, 2.03, 2.01, 1.99])
    row = K.compare_pair(a, b, "time_s", None, CFG)
    assert row["verdict"] == K.A_BETTER and row["mean_diff"] == pytest.approx(-1.0)
    assert row["points"] == "" and row["metric"] == "time_s"


def test_too_few_timing_repeats_give_no_verdict():
    """3 repeats against 3: the bootstrap CI may exclude 0, but no test of so few can be significant."""
    a = _timed("sis", "a", 1.0, [0.99, 1.0, 1.01])
    b = _timed("tdeform", "b", 2.0, [1.98, 2.0, 2.03, 2.01, 1.99])
    row = K.compare_pair(a, b, "time_s", None, CFG)
    assert row["ci_high"] < 0          # the interval is still reported
    assert row["verdict"] == "n/a: 3 timing repeats (seeds × eval.timing_repeats), fewer than 5"


# ---------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("field,value,what", [
    ("dataset", "synth_body", "datasets"), ("size", "tiny", "sizes"), ("profile", "test", "profiles"),
])
def test_runs_of_different_data_are_refused_naming_both(field, value, what):
    v = np.ones(5)
    a = rec("sis_local", [sr_metrics({"1000": v})], path="runs/A")
    b = rec("bci", [sr_metrics({"1000": v}, **{field: value})], path="runs/B")
    with pytest.raises(UserError, match=f"cannot compare runs/A with runs/B: {what} differ"):
        K.compare_pair(a, b, "l2_mm", "1000", CFG)


def test_runs_with_different_test_subsets_are_refused():
    v = np.ones(5)
    a = rec("sis_local", [sr_metrics({"1000": v})], path="runs/A")
    for b in (rec("bci", [sr_metrics({"1000": v}, seed=3)], path="runs/B"),             # other seed
              rec("bci", [sr_metrics({"1000": v}, repeats=2)], path="runs/B")):         # other repeats
        with pytest.raises(UserError, match="cannot compare runs/A with runs/B: .*(seeds|subsets)"):
            K.compare_pair(a, b, "l2_mm", "1000", CFG)
    old = sr_metrics({"1000": v})
    del old["sr_inputs"]
    with pytest.raises(UserError, match="runs/B has no 'sr_inputs'"):
        K.compare_pair(a, rec("bci", [old], path="runs/B"), "l2_mm", "1000", CFG)
    with pytest.raises(UserError, match=r"test-set sizes \(seed 2\) differ \(5 vs 6\)"):
        K.compare_pair(a, rec("bci", [sr_metrics({"1000": v}, n_test=6)], path="runs/B"), "l2_mm", "1000", CFG)


def test_runs_with_different_seeds_give_an_unpaired_row_not_an_abort():
    rng = np.random.default_rng(5)
    v2, v3, w = errors(rng), errors(rng), errors(rng)
    a = rec("sis_local", [sr_metrics({p: v2 for p in K.SR_POINTS}), sr_metrics({p: v3 for p in K.SR_POINTS}, seed=3)])
    b = rec("bci", [sr_metrics({p: w for p in K.SR_POINTS})])
    df = K.comparisons_frame([a, b], CFG)
    assert len(df) == len(K.SR_POINTS) and set(df["verdict"]) == {"n/a: seeds differ ([2, 3] vs [2])"}
    r = df.iloc[0]
    assert r["a_mean"] == pytest.approx((v2.mean() + v3.mean()) / 2) and r["b_mean"] == pytest.approx(w.mean())
    assert math.isnan(r["ci_low"]) and math.isnan(r["ci_high"])
    cl = C.claims_frame(df, CFG).set_index("claim")
    assert cl.loc["C6", "statistics"].startswith(f"inconclusive: {len(K.SR_POINTS)} of {len(K.SR_POINTS)} "
                                                 "comparisons without a verdict (seeds differ")
    assert "single seed" not in cl.loc["C6", "verdict"]          # the seeds differ; neither run has one seed only
    with pytest.raises(UserError, match="seeds"):          # compare_pair itself still refuses the pair
        K.compare_pair(a, b, "l2_mm", K.SR_POINTS[0], CFG)


def test_missing_per_mesh_errors_name_both_runs():
    a = rec("sis_local", [sr_metrics({"1000": np.ones(5)})], path="runs/A")
    b = rec("bci", [sr_metrics({"500": np.ones(5)}, n_test=5)], path="runs/B")
    with pytest.raises(UserError, match=r"cannot compare runs/B with runs/A: runs/B has no per-mesh errors"):
        K.compare_pair(a, b, "l2_mm", "1000", CFG)


def test_load_run_reads_seed_folders(tmp_path):
    for s in (2, 3):
        save_json(tmp_path / f"seed{s}" / "metrics.json", sr_metrics({"1000": np.full(4, float(s))}, seed=s))
    save_json(tmp_path / "metrics.json", {**sr_metrics({"1000": np.full(4, 2.5)}), "seeds": [2, 3], "seed": None,
                                          "method": "sis_local"})
    r = K.load_run(tmp_path)
    assert r.seeds == (2, 3) and [m["seed"] for m in r.per_seed] == [2, 3] and r.method == "sis_local"
    (tmp_path / "seed3" / "metrics.json").unlink()
    with pytest.raises(UserError, match="lists seed 3 but .*seed3.*metrics.json is missing"):
        K.load_run(tmp_path)


# ---------------------------------------------------------------------------------------- claims
def _frame(verdicts_by_pair, n_seeds=2, converged_=True, rel=-0.2, datasets=("synth_face", "synth_body")):
    """A comparisons frame with the given verdict for every (task, metric, a, b) pair and dataset."""
    rows = []
    for (task, metric, a, b), v in verdicts_by_pair.items():
        for ds in datasets:
            for p in (K.SR_POINTS if task == K.SUPER_RESOLUTION else ("",)):
                d = {K.A_BETTER: -1.0, K.B_BETTER: 1.0, K.NO_DIFF: 0.0}[v]
                rows.append({"dataset": ds, "task": task, "metric": metric, "points": p, "a": a, "b": b,
                             "n_meshes": 50, "n_seeds": n_seeds, "n_subsets": 4, "a_mean": 5 + d, "b_mean": 5.0,
                             "mean_diff": d, "ci_low": d - 0.5, "ci_high": d + 0.5, "seed_ci95": 0.1,
                             "rel_diff": rel if v != K.NO_DIFF else 0.01, "verdict": v,
                             "a_converged": converged_, "b_converged": None if b == "bci" else converged_,
                             "profile": "quick", "size": "small", "a_decoder_params": 1, "b_decoder_params": 1})
    return pd.DataFrame(rows)


PAPER_SAYS = {("reconstruction", "l2_mm", "sis", "tdeform"): K.A_BETTER,
              ("reconstruction", "l2_mm", "sis", "feastnet"): K.A_BETTER,
              ("reconstruction", "l2_mm", "sis", "lsa_small"): K.NO_DIFF,
              ("reconstruction", "time_s", "sis", "lsa_small"): K.A_BETTER,
              ("reconstruction", "time_s", "sis", "feastnet"): K.A_BETTER,
              ("reconstruction", "time_s", "sis", "tdeform"): K.A_BETTER,
              ("super_resolution", "l2_mm", "sis_local", "bci"): K.A_BETTER,
              ("super_resolution", "l2_mm", "sis_local", "sis_wo_fusion"): K.A_BETTER}


def test_claims_reproduced_contradicted_and_gated():
    df = _frame(PAPER_SAYS)
    # C4 says SIS is *worse* than LSA-small/FeaStNet on the body: with A better there it is contradicted
    out = C.claims_frame(df, CFG).set_index("claim")
    assert list(out.index) == [f"C{i}" for i in range(1, 8)]
    for c in ("C1", "C2", "C3", "C5", "C6", "C7"):
        assert out.loc[c, "verdict"] == "reproduced", (c, out.loc[c, "verdict"])
    assert out.loc["C4", "verdict"] == "contradicted"
    # one seed: every claim reads inconclusive: single seed, the statistics column keeps the rest
    one = C.claims_frame(_frame(PAPER_SAYS, n_seeds=1), CFG).set_index("claim")
    assert all(v.startswith("inconclusive: single seed") for v in one["verdict"])
    assert one.loc["C1", "statistics"] == "reproduced"
    # not converged: inconclusive for the L2 claims; timing (C5) does not depend on it
    nc = C.claims_frame(_frame(PAPER_SAYS, converged_=False), CFG).set_index("claim")
    assert nc.loc["C6", "verdict"].startswith("inconclusive: not converged (sis_local/")
    assert nc.loc["C5", "verdict"] == "reproduced"
    # a missing pair
    part = df[~((df.b == "sis_wo_fusion") & (df.dataset == "synth_body"))]
    assert "missing comparisons (synth_body/sis_wo_fusion@500" in C.claims_frame(part, CFG).set_index("claim").loc["C7", "verdict"]
    # the real datasets answer for the paper's as the stand-ins do (the claims named synth_* only: every
    # claim read "missing" on a COMA + DFAUST report)
    real = C.claims_frame(_frame(PAPER_SAYS, datasets=("coma", "dfaust")), CFG).set_index("claim")
    assert real["verdict"].to_dict() == out["verdict"].to_dict()
    assert "coma: SIS − FeaStNet" in real.loc["C2", "evidence"] and "dfaust" not in real.loc["C2", "evidence"]
    assert C.data_sentence(["coma", "dfaust"]).startswith("Our data: the paper's datasets themselves (coma = COMA")
    assert "synth_face ↔ COMA" in C.data_sentence(["synth_face", "dfaust"]) and "dfaust = DFAUST" in C.data_sentence(["synth_face", "dfaust"])
    # a claim none of whose runs exist (the reference variant trains no LSA-small): nothing converged or not
    sr_only = C.claims_frame(df[df.task == K.SUPER_RESOLUTION], CFG).set_index("claim")
    assert sr_only.loc["C1", "converged"] == "n/a (no runs)" and sr_only.loc["C1", "evidence"] == "no runs"
    assert sr_only.loc["C5", "converged"] == "n/a (timing)" and sr_only.loc["C7", "converged"] == "yes"


def test_on_par_is_a_band_and_a_test():
    says = dict(PAPER_SAYS)
    df = _frame(says)
    out = C.claims_frame(df, CFG).set_index("claim")
    assert out.loc["C3", "verdict"] == "reproduced"            # not significant, |rel| 1 % ≤ 5 %
    says[("reconstruction", "l2_mm", "sis", "lsa_small")] = K.B_BETTER
    out = C.claims_frame(_frame(says, rel=0.2), CFG).set_index("claim")
    assert out.loc["C3", "verdict"] == "contradicted"          # significant and 20 % apart
    out = C.claims_frame(_frame(says, rel=0.02), CFG).set_index("claim")
    assert out.loc["C3", "verdict"].startswith("inconclusive: significant but within ±5 %")
    wide = K.CompareConfig(bootstrap=2000, on_par_rel=0.0)
    assert C.claims_frame(_frame(PAPER_SAYS), wide).set_index("claim").loc["C3", "verdict"].startswith("inconclusive")


def test_no_significant_difference_is_inconclusive():
    says = dict(PAPER_SAYS)
    says[("super_resolution", "l2_mm", "sis_local", "sis_wo_fusion")] = K.NO_DIFF
    out = C.claims_frame(_frame(says), CFG).set_index("claim")
    assert out.loc["C7", "verdict"] == "inconclusive: no significant difference in 6 of 6 comparisons"


def test_compare_config_rejects_bad_values():
    with pytest.raises(UserError, match="unknown field"):
        K.CompareConfig.from_mapping({"bootstrapp": 10})
    with pytest.raises(UserError, match="level"):
        K.CompareConfig.from_mapping({"level": 1.5})


# ---------------------------------------------------------------------------------------- convergence
def test_converged_rule():
    assert converged([10, 5, 3, 2.9, 2.88]) is True                 # last epoch: 0.7 % better than before
    assert converged([10, 8, 6, 5, 4]) is False                      # last epoch: 20 % better
    assert converged([10, 8, 6, 5, 4], min_rel_improvement=0.25) is True
    assert converged([5.0]) is None                                  # one epoch: cannot tell
    assert converged([10] * 8 + [9.9, 9.0], window=0.2) is False     # window = last 2 epochs
    assert converged([10] * 8 + [9.9, 9.0], window=0.1) is False
    assert converged([10] * 8 + [9.0, 9.9], window=0.1) is True      # the best was before the window


def test_a_users_method_is_compared_with_the_papers_method_and_extra_pairs_are_read(capsys):
    rng = np.random.default_rng(11)
    v, w = errors(rng), errors(rng, base=7.0)
    sis, mine = rec("sis_local", [sr_metrics({p: v for p in K.SR_POINTS})]), rec("mine", [sr_metrics({p: w for p in K.SR_POINTS})])
    bci = rec("bci", [sr_metrics({p: v + 1 for p in K.SR_POINTS})])
    df = K.comparisons_frame([sis, mine, bci], CFG)
    auto = df[df["a"] == "mine"]
    assert set(auto["b"]) == {"sis_local"} and len(auto) == len(K.SR_POINTS) and set(auto["verdict"]) == {K.B_BETTER}
    cfg = K.CompareConfig.from_mapping({"bootstrap": 2000, "extra_pairs": [["super_resolution", "l2_mm", "mine", "bci"]]})
    df2 = K.comparisons_frame([sis, mine, bci], cfg)
    assert set(df2[df2["a"] == "mine"]["b"]) == {"sis_local", "bci"}
    assert "warning" not in capsys.readouterr().err
    # a pair naming a method without runs (a typo): no row, and a warning saying which
    typo = K.CompareConfig.from_mapping({"extra_pairs": [["super_resolution", "l2_mm", "mine", "bcj"]]})
    assert len(K.comparisons_frame([sis, mine, bci], typo)) == len(df)
    assert ("warning: compare.extra_pairs [super_resolution, l2_mm, mine, bcj]: no super_resolution run of bcj "
            "among the runs (methods with super_resolution runs: bci, mine, sis_local); no row for it") in capsys.readouterr().err
    assert C.claims_frame(df2, cfg).set_index("claim").loc["C6", "statistics"] == C.claims_frame(df, CFG).set_index("claim").loc["C6", "statistics"]
    for bad, match in ((["reconstruction", "l2_mm", "mine"], r"extra_pairs\[0\]: expected \[task, metric"),
                       (["recon", "l2_mm", "mine", "sis"], "task 'recon' is not one of"),
                       (["super_resolution", "time_s", "mine", "bci"], "metric 'time_s' is not one of super_resolution's"),
                       (["reconstruction", "l2_mm", "sis", "sis"], "with itself")):
        with pytest.raises(UserError, match=match):
            K.CompareConfig.from_mapping({"extra_pairs": [bad]})
