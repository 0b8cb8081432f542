"""Parameter budgets (SPEC §4.8): reference counts (analytic and instantiated, no data files),
the ±1 % solver, impossible budgets, and the ``benchmarks.params`` entry point."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from data_pipelines.errors import UserError
from methods import budget as B
from methods.blocks.encoder import encoder_params
from methods.context import TemplateContext
from methods.feastnet import FeaStNet
from methods.lsa_small import LSASmall
from methods.sis import SIS
from methods.sis_local import SISLocal
from methods.tdeform import TDeform

REPO = Path(__file__).resolve().parents[1]
COMA = [5023, 1256, 314, 79, 20]
DFAUST = [6890, 1723, 431, 108, 27]
FACE_PARTS = [3931, 546, 546]
BODY_PARTS = [1653, 1323, 1274, 1274, 690, 676]         # 6 parts (hands/feet merged), sums to 6890


@pytest.fixture(scope="module")
def coma():
    return TemplateContext.from_sizes(5023, FACE_PARTS, COMA, name="coma")


@pytest.fixture(scope="module")
def dfaust():
    return TemplateContext.from_sizes(6890, BODY_PARTS, DFAUST, name="dfaust")


def test_reference_counts_analytic():
    assert encoder_params(COMA) == 821_332
    assert B.lsa_small_decoder_params(COMA, [128, 64, 32, 32, 16, 3]) == 378_123
    assert B.lsa_small_decoder_params(DFAUST, [128, 92, 64, 32, 16, 3]) == 547_231
    assert B.tdeform_decoder_params(6, 260) == 375_183
    assert B.tdeform_decoder_params(8, 270) == 549_453
    assert B.sis_decoder_params([5, 3, 3], [256, 80, 80]) == 377_289
    assert B.sis_decoder_params([5, 5, 5, 5, 4, 4], [131] * 6) == 547_074
    assert B.sis_decoder_params([5, 5] + [4] * 8, [101] * 10) == 543_814


def test_reference_counts_instantiated(coma, dfaust):
    n = lambda m: sum(p.numel() for p in m.decoder_modules()[0].parameters())
    lsa = LSASmall(coma, channels=[128, 64, 32, 32, 16, 3])
    assert lsa.decoder_parameters() == n(lsa) == 378_123
    assert lsa.total_parameters() - lsa.decoder_parameters() == 821_332
    td = TDeform(coma, depth=6, width=260)
    assert td.decoder_parameters() == 375_183
    for scale in ("pi", "2pi"):
        s = SIS(coma, depths=[5, 3, 3], widths=[256, 80, 80], fourier_scale=scale)
        assert s.decoder_parameters() == n(s) == 377_289
        assert s.total_parameters() == sum(p.numel() for p in s.parameters()) == 377_289 + 821_332
    body = SIS(dfaust, depths=[5, 5, 5, 5, 4, 4], widths=[131] * 6)
    assert body.decoder_parameters() == 547_074


def test_solver_hits_paper_budgets(coma, dfaust):
    for ctx, target in ((coma, 378_000), (dfaust, 547_000)):
        for cls in (SIS, LSASmall, FeaStNet, TDeform):
            m = cls(ctx)                                  # family from the name: paper budget
            assert m.budget_target == target
            assert abs(m.decoder_parameters() - target) <= 0.01 * target, (cls, m.decoder_parameters())
    assert SIS(coma).widths == [256, 80, 80] and SIS(dfaust).widths == [131] * 6
    assert LSASmall(coma).channels == [128, 64, 32, 32, 16, 3]
    assert LSASmall(dfaust).channels == [128, 92, 64, 32, 16, 3]


SMALL = (1300, [1000, 150, 150], [1300, 325, 82, 21])     # synth_face small: quick profile
TINY = (540, [420, 60, 60], [540, 135, 34])


@pytest.mark.parametrize("sizes,scale", [(SMALL, 1 / 8), (SMALL, 0.1), (TINY, 0.05), (TINY, 1.0),
                                         (SMALL, 2.0), ((5023, FACE_PARTS, COMA), 0.5)])
def test_solver_within_tolerance_on_scaled_and_small_templates(sizes, scale):
    for ctx in (TemplateContext.from_sizes(*sizes, name="synth_face"),):
        for cls in (SIS, LSASmall, FeaStNet, TDeform):
            m = cls(ctx, budget_scale=scale)
            t = m.budget_target
            assert t == round(378_000 * scale)
            assert abs(m.decoder_parameters() - t) <= 0.01 * t, (cls.__name__, m.decoder_parameters(), t)
        # sis_local / sis_wo_fusion share the sis widths
        s = SIS(ctx, budget_scale=scale)
        assert SISLocal(ctx, budget_scale=scale).widths == SISLocal(ctx, fusion="none", budget_scale=scale).widths == s.widths


def test_total_count_and_impossible_budgets(coma):
    m = SIS(coma, budget=1_300_000, count="total")
    assert abs(m.total_parameters() - 1_300_000) <= 13_000
    with pytest.raises(UserError, match="encoder"):
        SIS(coma, budget=500_000, count="total")               # below the 821K encoder alone
    with pytest.raises(UserError, match="smallest possible lsa_small"):
        LSASmall(coma, budget=47_250)       # quick's 1/8 on a full template: per-vertex terms ≈ 98K
    with pytest.raises(UserError, match="budget"):
        SIS(coma, budget=-5)


def test_params_entry_point(tmp_path):
    """One subprocess: the Hydra app prints a table to stderr and the JSON path as stdout's last line."""
    out = subprocess.run(
        [sys.executable, "-m", "benchmarks.params", "dataset=synth_face", "dataset.size=tiny",
         "params.budget=40000", f"out_dir={tmp_path}", f"hydra.run.dir={tmp_path}", f"paths.data={tmp_path / 'nodata'}"],
        cwd=REPO, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    path = Path(out.stdout.strip().splitlines()[-1])
    rows = json.loads(path.read_text())
    assert [r["method"] for r in rows] == ["sis", "sis_local", "sis_wo_fusion", "sis_wo_fusion_matched", "lsa_small",
                                           "feastnet", "tdeform", "bci"]
    by = {r["method"]: r for r in rows}
    for name in B.TABLE1_METHODS:
        assert by[name]["target"] == 40_000 and abs(by[name]["decoder_params"] - 40_000) <= 400
    assert by["sis_local"]["target"] is None and by["bci"]["decoder_params"] == 0
    assert by["lsa_small"]["continuous"] is False and by["sis"]["continuous"] is True
    assert "lsa_small" in out.stderr and "decoder" in out.stderr
    bad = subprocess.run([sys.executable, "-m", "benchmarks.params", "dataset=synth_face",
                          "dataset.size=tiny", "params.budget=100", f"out_dir={tmp_path}", f"hydra.run.dir={tmp_path}",
                          f"paths.data={tmp_path / 'nodata'}"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "error: params.budget" in bad.stderr
    # a user's method (hydra.searchpath): counted beside the built-in ones, against the same budget
    (tmp_path / "conf" / "method").mkdir(parents=True)
    (tmp_path / "conf" / "method" / "constant.yaml").write_text("_target_: test_methods_config.ConstantMethod\nname: constant\n")
    own = subprocess.run([sys.executable, "-m", "benchmarks.params", "dataset=synth_face", "dataset.size=tiny",
                          "params.budget=40000", "method=constant", f"hydra.searchpath=[file://{tmp_path / 'conf'}]",
                          f"out_dir={tmp_path / 'own'}", f"hydra.run.dir={tmp_path / 'own'}", f"paths.data={tmp_path / 'nodata'}"],
                         cwd=REPO, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(REPO / "tests")})
    assert own.returncode == 0, own.stderr
    mine = json.loads(Path(own.stdout.strip().splitlines()[-1]).read_text())[-1]
    assert mine["method"] == "constant" and mine["target"] == 40_000 and mine["within_tolerance"] is False


def test_budget_matched_ablation_widths():
    """method.match_budget: SIS w/o's decoder widths solved to SIS local's decoder count (±1 %);
    at the quick synth_face widths the plain ablation has about half the decoder (46,861 vs 91,711)."""
    from methods.budget import sis_local_params, solve_sis_local_matched

    depths, widths = [5, 3, 3], [71, 22, 22]
    fused = sis_local_params(depths, widths, depths, widths, "paper")[0]
    plain = sis_local_params(depths, widths, depths, widths, "none")[0]
    assert (fused, plain) == (91_711, 46_861)
    matched, target = solve_sis_local_matched(depths, widths, "none")
    assert target == fused and matched != widths
    got = sis_local_params(depths, matched, depths, widths, "none")[0]
    assert abs(got - fused) <= 0.01 * fused


PARTS6 = ["head", "torso", "left_arm", "right_arm", "left_leg", "right_leg"]
PARTS10 = PARTS6 + ["left_hand", "right_hand", "left_foot", "right_foot"]


def test_body_layout_picks_parts_by_name_and_keeps_mirror_pairs_alike():
    # synth_body full sizes: the arms differ by 10 vertices, the legs are the larger pair
    sizes6 = [502, 2751, 592, 602, 1233, 1210]
    assert B.sis_layout(sizes6, "body", PARTS6)[0] == [5, 5, 4, 4, 5, 5]
    # arms (with hands) larger than legs: the arms are the deep pair
    assert B.sis_layout([900, 2000, 1300, 1290, 700, 710], "body", PARTS6)[0] == [5, 5, 5, 5, 4, 4]
    # the reference code's 10 parts: head and torso D5 whatever their sizes (shared notes §3.2)
    sizes10 = [502, 2751, 400, 410, 900, 880, 192, 192, 333, 330]
    assert B.sis_layout(sizes10, "body", PARTS10)[0] == [5, 5] + [4] * 8
    assert B.reference_sr_layout(sizes10, "body", 200_000, part_names=PARTS10)[0][:3] == [6, 6, 4]
    # no names: the largest parts, as before
    assert B.sis_layout(sizes6, "body")[0] == [4, 5, 4, 5, 5, 5]
    # the face: the head by name even where an unnamed-size rule would pick another part
    assert B.sis_layout([100, 500, 90], "face", ["head", "skin", "eye"])[0] == [5, 3, 3]
    # the paper's count is unchanged: 4 × D5 + 2 × D4 at W131
    d = B.sis_layout(sizes6, "body", PARTS6)[0]
    assert B.sis_decoder_params(d, [131] * 6) == 547_074


def test_solver_counts_the_configured_fourier_features(coma):
    for n_freqs in (5, 16):
        m = SIS(coma, n_freqs=n_freqs)
        assert abs(m.decoder_parameters() - 378_000) <= 0.01 * 378_000, (n_freqs, m.decoder_parameters())
    ctx = TemplateContext.from_sizes(1300, [1000, 150, 150], [1300, 325, 82, 21], name="synth_face")
    for n_freqs, fusion in ((5, "none"), (16, "paper"), (5, "mixer")):
        m = SISLocal(ctx, fusion=fusion, n_freqs=n_freqs, budget_scale=0.375, match_budget=fusion != "paper",
                     n_bases=16)
        got = m.decoder_parameters()
        assert m.budget_target is None or abs(got - m.budget_target) <= 0.01 * m.budget_target, (n_freqs, fusion, got)
