# @package _global_
# A converged study on 2 CPU cores (issue 11): every method of one dataset (4 reconstruction + 2
# trained super-resolution methods + BCI) × 3 seeds in ≤ 2 h; `sh benchmarks/studies/study.sh`.
#
# Sizing (measured on 2 idle AMD EPYC cores, AVX2 only, fp32; synth_face small: 804 train meshes,
# batch 16 → 51 steps per epoch; seconds per epoch at budget_scale 0.375):
#   sis 8.5, lsa_small 7.3, feastnet 14, tdeform 12.8, sis_local 20, sis_wo_fusion 12
#   → 75 s for one epoch of all six, × 3 seeds = 225 s per epoch of the study.
#   20 epochs → 75 min of training, + ~15 min of evaluation (4 SR draws × 3 point counts × 100
#   test meshes, dense error on 64), data stages and process start-up → ~90 min per dataset,
#   leaving a quarter of the 2 h for a loaded machine. synth_body costs about the same.
# Budget: 0.375 × the paper's Table I counts (face 141.8K, body 205.1K decoder parameters) is the
#   smallest quarter-step scale at which no hidden layer of any method is narrower than 8 channels
#   (face LSA-small channels [70, 17, 17, 9]; at 0.25 it has a 5-channel layer): params.min_channels
#   refuses a narrower one.
# Convergence: the paper's schedule (lr ×0.98 a epoch for 200 epochs, 0.0176 in all) compressed into
#   20 epochs: ×0.817 a epoch, the same total decay; the last 20 % of the epochs run at ≤ 4 % of the
#   initial rate. Every method gets the same epochs, batch and schedule.
# Precision: fp32. bf16 is not native on the AVX2 EPYCs (37-57× slower there, results/perf.md), and
#   a study committed from one machine must mean the same numbers on the next.
profile_name: study
seeds: [2, 3, 4]
paths:
  results: results/study/${variant_name}   # results/study/paper, results/study/reference
dataset:
  size: small
train:
  epochs: 20
  batch_size: 16
  lr: 1.0e-3
  lr_decay: 0.817
  precision: fp32
params:
  budget_scale: 0.375
  min_channels: 8
eval:
  dense_max_meshes: 64
