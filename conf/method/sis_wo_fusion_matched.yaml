# SIS_w/o, budget-matched (issue 10): sis_local with fusion=none whose decoder widths are solved to
# the decoder parameter count of the variant's sis_local (match_fusion; the paper's ablation,
# sis_wo_fusion, keeps the widths and so has about half the decoder). Not in the default matrix;
# train it with
#   python -m benchmarks.train method=sis_wo_fusion_matched task=super_resolution dataset=<d>
# (it lands in runs/<profile>/<d>-<size>/super_resolution/sis_wo_fusion_matched/, beside the other
# runs) and the report adds it to the ablation table, figure and comparisons.
_target_: methods.sis_local.SISLocal
name: sis_wo_fusion_matched
fusion: none             # the paper's ablation SIS_w/o: the decoder sees only ẑ
feat: 64
n_freqs: 10
fourier_scale: ${variant_settings.fourier_scale}  # pi (paper) | 2pi (reference code)
depths: null
widths: null
width: null
width_ratios: null
enc_depths: null         # per-part point-encoder layout; null = the decoder's
enc_widths: null
layout: ${variant_settings.sr_layout}  # paper (widths solved for sis) | reference (the code's PaiNerf layout at the same decoder count)
activation: gelu
n_bases: 32              # mixer only
match_budget: true       # true (fusion none|mixer): decoder widths solved to the fused decoder's count (budget-matched ablation)
match_fusion: ${variant_settings.fusion}   # the fusion whose decoder count match_budget matches (the variant's SIS local)
family: ${oc.select:dataset.kind,null}     # face | body: paper budget + default layout
budget: ${oc.select:params.budget,null}     # absolute decoder target; null = paper budget × scale
budget_scale: ${oc.select:params.budget_scale,1.0}
count: ${oc.select:params.count,decoder}    # decoder (paper column) | total
