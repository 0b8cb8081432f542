"""Issue 11: ``profile=study`` (every method ≥ 8 channels, 3 seeds) and the ``variant`` group
(``paper`` = what ran before; ``reference`` = every setting of the author's code at once)."""
from __future__ import annotations

import pytest

from bench_helpers import compose_cfg
from benchmarks import params as P
from benchmarks.stages import launch
from benchmarks.tables import profile_name
from data_pipelines.errors import UserError
from methods import build_method
from methods.budget import hidden_widths, reference_sr_layout, sis_local_params
from test_coma_e2e import write_coma_tree

METHODS = ("sis", "sis_local", "sis_wo_fusion", "lsa_small", "feastnet", "tdeform")


def test_study_profile_keys():
    cfg = compose_cfg(["profile=study"])
    assert cfg.profile_name == "study" and list(cfg.seeds) == [2, 3, 4]
    assert cfg.params.min_channels == 8 and cfg.dataset.size == "small" and cfg.train.precision == "fp32"
    # the paper's total lr decay (0.98^200) over the study's epochs
    assert abs(cfg.train.lr_decay ** cfg.train.epochs - 0.98 ** 200) < 0.002
    assert str(cfg.paths.results) == "results/study/paper"
    assert str(compose_cfg(["profile=study", "variant=reference"]).paths.results) == "results/study/reference"


@pytest.mark.parametrize("dataset", ["synth_face", "synth_body"])
@pytest.mark.parametrize("variant", ["paper", "reference"])
def test_study_budget_gives_every_method_8_channels(dataset, variant, tmp_path):
    cfg = compose_cfg([f"dataset={dataset}", "profile=study", f"variant={variant}", f"paths.data={tmp_path}"])
    ctx = P.build_context(cfg)             # count-only context from the generator's template
    rows = P.count_methods(cfg, ctx, METHODS)
    for r in rows:
        if r["target"] is not None:
            assert r["within_tolerance"], r
    for name in METHODS:
        model = build_method(P.method_config(cfg, name).method, ctx)
        assert min(min(ws) for ws in hidden_widths(model).values()) >= 8, (name, hidden_widths(model))


@pytest.mark.parametrize("variant", ["paper", "reference"])
def test_budget_matched_ablation_matches_the_variants_sis_local(variant, tmp_path):
    """sis_wo_fusion_matched gets the decoder count of the SIS local it ablates: Eq. 6 fusion in the
    paper variant, the code's mixer (and layout) in the reference one (±1 %)."""
    cfg = compose_cfg(["dataset=synth_face", "profile=study", f"variant={variant}", f"paths.data={tmp_path}"])
    ctx = P.build_context(cfg)
    by = {r["method"]: r for r in P.count_methods(cfg, ctx, ["sis_local", "sis_wo_fusion", "sis_wo_fusion_matched"])}
    fused, matched = by["sis_local"]["decoder_params"], by["sis_wo_fusion_matched"]["decoder_params"]
    assert abs(matched - fused) <= 0.01 * fused, (variant, fused, matched)
    assert by["sis_wo_fusion"]["decoder_params"] < 0.8 * fused      # the paper's ablation keeps the widths


def test_min_channels_refuses_a_narrow_layer_naming_the_key(tmp_path):
    cfg = compose_cfg(["dataset=synth_face", "profile=study", "params.budget_scale=0.125", f"paths.data={tmp_path}"])
    ctx = P.build_context(cfg)
    with pytest.raises(UserError, match=r"params\.min_channels=8: lsa_small has a 2-channel layer"):
        P.count_methods(cfg, ctx, ["lsa_small"])
    # without the key (quick profile) the same budget builds
    assert P.count_methods(compose_cfg(["dataset=synth_face", "profile=quick", f"paths.data={tmp_path}"]),
                           ctx, ["lsa_small"])


def test_paper_variant_is_the_previous_default():
    for task in ("reconstruction", "super_resolution"):
        cfg = compose_cfg([f"task={task}", "method=sis_local" if task == "super_resolution" else "method=sis"])
        assert cfg.variant_name == "paper" and cfg.method.fourier_scale == "pi"
        assert cfg.train.laplacian == "uniform_l1" and cfg.train.laplacian_weight == 0.05
        assert cfg.task.normalize is True
        assert cfg.train.weight_decay == pytest.approx(5e-5) and cfg.train.no_decay == "per_vertex"
    assert compose_cfg(["method=sis_local"]).method.fusion == "paper"
    assert compose_cfg(["method=sis_local"]).method.layout == "paper"
    assert compose_cfg(["dataset=synth_body"]).dataset.parts == 6
    assert str(compose_cfg().paths.results) == "results" and str(compose_cfg().paths.data) == "data"


def test_reference_variant_sets_every_code_difference():
    ref = ["variant=reference"]
    sr = compose_cfg(ref + ["task=super_resolution", "method=sis_local", "dataset=synth_body"])
    assert (sr.method.fusion, sr.method.fourier_scale, sr.method.layout) == ("mixer", "2pi", "reference")
    assert sr.task.normalize is False and sr.train.laplacian == "combinatorial_l2"
    assert sr.train.laplacian_weight == 0.05 and sr.dataset.parts == 10
    # the code's 5e-5 decay on its 20·L1 + Lap = 2.5e-6 on that loss divided by 20 (Adam: scale-free step)
    assert sr.train.weight_decay == pytest.approx(2.5e-6) and sr.train.no_decay == "reference"
    wo = compose_cfg(ref + ["task=super_resolution", "method=sis_wo_fusion"])
    assert wo.method.fusion == "none" and wo.method.fourier_scale == "2pi"   # the ablation stays an ablation
    rec = compose_cfg(ref + ["method=sis"])
    assert rec.train.laplacian == "off" and rec.task.normalize is True and rec.method.fourier_scale == "2pi"
    assert rec.train.weight_decay == pytest.approx(5e-5)      # its reconstruction loop: plain L1, 5e-5
    # its own data (10-part body), runs and results: nothing of the paper variant is overwritten
    assert (str(rec.paths.data), str(rec.paths.runs), str(rec.paths.results)) == (
        "data/reference", "runs/reference", "results/reference")
    assert compose_cfg(ref + ["dataset=synth_face"]).dataset.parts is None
    # a command-line key still wins over the variant
    assert compose_cfg(ref + ["task=super_resolution", "method=sis_local", "method.fusion=paper"]).method.fusion == "paper"


def test_reference_sr_layout_is_the_code_layout_at_the_paper_budget():
    sizes, names = [84, 440, 85, 85, 145, 145, 67, 67, 66, 66], ["head", "torso", "left_arm", "right_arm", "left_leg",
                                                                 "right_leg", "left_hand", "right_hand", "left_foot", "right_foot"]
    target = 400_000
    ed, ew, dd, dw = reference_sr_layout(sizes, "body", target, "mixer", 64, names)
    assert ed == dd == [6, 6] + [4] * 8                       # head and torso by name, not the legs by size
    assert ew == dw and ew[0] == ew[1] and all(abs(w - ew[0] / 2) <= 1 for w in ew[2:])
    assert abs(sis_local_params(dd, dw, ed, ew, "mixer")[0] - target) <= 0.01 * target
    ed, ew, dd, dw = reference_sr_layout(sizes, "body", target)          # no names: the two largest parts
    assert [i for i, d in enumerate(dd) if d == 6] == [1, 4]
    ed, ew, dd, dw = reference_sr_layout([1000, 150, 150], "face", 200_000, "mixer")
    assert (ed, dd) == ([6, 3, 3], [8, 4, 4])


def test_face_refuses_ten_parts_naming_the_key(tmp_path):
    from data_pipelines.prepare import prepare

    with pytest.raises(UserError, match=r"dataset\.parts"):
        prepare(compose_cfg(["dataset=synth_face", "profile=test", "dataset.parts=10", f"paths.data={tmp_path}"]))
    # data prepared without the key, then a run with it: the key's error, not "prepared with other settings"
    from benchmarks.rundata import check_prepared_matches

    cfg = compose_cfg(["dataset=synth_face", "profile=test", "dataset.parts=10"])
    with pytest.raises(UserError, match=r"^dataset\.parts: synth_face parts are its 3 components"):
        check_prepared_matches({"dataset": {"name": "synth_face", "parts": None}}, cfg, tmp_path)
    write_coma_tree(tmp_path / "coma", frames=2)
    with pytest.raises(UserError, match=r"dataset\.parts=10: this dataset's template has no part labels"):
        prepare(compose_cfg(["dataset=coma", f"dataset.root={tmp_path / 'coma'}", "profile=test",
                             "dataset.parts=10", f"paths.data={tmp_path / 'data'}"]))


def test_launcher_carries_the_variant(tmp_path):
    params = launch.composed_params(["profile=study", "variant=reference"])
    choices, changed = launch.user_overrides(params)
    assert choices["variant"] == "reference" and choices["profile"] == "study" and changed == {}
    cmd, cfg = launch.build_command("train", {"dataset": "synth_body", "method": "sis_local",
                                              "task": "super_resolution"}, params)
    assert "variant=reference" in cmd and cfg.method.fusion == "mixer" and cfg.dataset.parts == 10
    assert cmd[-1].startswith("hydra.run.dir=runs/reference/study/synth_body-small/super_resolution/sis_local")
    # a key the variant sets, changed with -S, is forwarded as an override of its own
    params = launch.composed_params(["profile=test", "method=sis", "method.fourier_scale=2pi"])
    assert launch.user_overrides(params)[1] == {"method.fourier_scale": "2pi"}


def test_tables_label_the_variant():
    assert profile_name({"profile": "study", "variant": "reference"}) == "study (reference variant)"
    assert profile_name({"profile": "study", "variant": "reference"}, variant=False) == "study"
    assert profile_name({"profile": "quick"}) == "quick"        # runs from before variants existed


def test_study_summary_side_by_side(tmp_path):
    """benchmarks.studies.summary: Table I ranks beside the paper's, fusion paper / mixer / none side
    by side with the paired verdicts, claims per variant, convergence counts (BCI not a trained run)."""
    import pandas as pd

    from benchmarks.studies.summary import write_summary

    def put(variant, name, rows):
        path = tmp_path / variant / name
        path.parent.mkdir(parents=True, exist_ok=True)
        pd.DataFrame(rows).to_csv(path, index=False)

    put("paper", "tables/table1.csv", [
        {"dataset": "synth_face", "method": m, "l2_mm": l2, "l2_mm_ci95_seeds": 0.1, "paper_l2_mm": p, "converged": c}
        for m, l2, p, c in (("sis", 1.0, 0.179, True), ("lsa_small", 2.0, 0.172, True), ("tdeform", 3.0, 0.946, False))])
    for v, fused in (("paper", "sis_local"), ("reference", "sis_local")):
        put(v, "tables/super_resolution.csv", [
            {"dataset": "synth_face", "method": m, "points": 100, "l2_mm": x, "l2_mm_ci95_seeds": 0.01, "converged": m != "bci" or None}
            for m, x in ((fused, 0.5 if v == "paper" else 0.6), ("sis_wo_fusion", 0.55), ("bci", 2.0))])
        put(v, "tables/comparisons.csv", [{"dataset": "synth_face", "task": "super_resolution", "a": "sis_local",
                                           "b": "sis_wo_fusion", "points": 100, "verdict": "A better", "mean_diff": -0.05,
                                           "ci_low": -0.07, "ci_high": -0.03}])
        put(v, "claims.csv", [{"claim": "C7", "statement": "fusion beats SIS w/o", "verdict": f"{v}-verdict"}])
    # the reference variant trains the SIS family only: one Table I method, nothing to rank
    put("reference", "tables/table1.csv", [{"dataset": "synth_face", "method": "sis", "l2_mm": 1.2,
                                            "l2_mm_ci95_seeds": 0.1, "paper_l2_mm": 0.179, "converged": False}])
    # a dataset only the reference variant has run: its BCI shows in its own column
    ref_sr = pd.read_csv(tmp_path / "reference" / "tables" / "super_resolution.csv")
    put("reference", "tables/super_resolution.csv", [*ref_sr.to_dict("records"), {
        "dataset": "synth_body", "method": "bci", "points": 100, "l2_mm": 40.0, "l2_mm_ci95_seeds": 0.01, "converged": None}])
    md = write_summary(tmp_path).read_text()
    assert "| synth_body | 100 | – | – | – | – | – | 40.0 ± 0.01 | – | – |" in md
    assert "our ranking differs from the paper's on COMA" in md            # 1 sis, 2 lsa vs the paper's lsa, sis
    # paper ranks are Table I's (LSA-small 1, SIS 2, FeaStNet 3, TDeform 4 on COMA), not ranks among those run
    assert "| TDeform | 3 ± 0.1 | 3 | 0.946 | 4 | no |" in md
    assert "only SIS ran in this variant: no ranking to compare with the paper's on COMA." in md
    assert "| SIS | 1.2 ± 0.1 | 1 | 0.179 | 2 | no |" in md
    assert ("| paper (Eq. 6) L2 mm | mixer (code) L2 mm | none (SIS w/o) L2 mm | none (code layout) L2 mm | "
            "BCI (paper variant) L2 mm | BCI (reference variant) L2 mm |") in md
    assert "| synth_face | 100 | 0.5 ± 0.01 | 0.6 ± 0.01 | 0.55 ± 0.01 | 0.55 ± 0.01 | 2 ± 0.01 | 2 ± 0.01 | A better" in md
    assert "| C7 | fusion beats SIS w/o | paper-verdict | reference-verdict |" in md
    assert "paper variant: 4 of 5 trained runs converged" in md and "still improving — tdeform/synth_face" in md
    with pytest.raises(UserError, match="no variant has tables"):
        write_summary(tmp_path / "empty")
