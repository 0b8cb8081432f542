# @package _global_
# A converged study on 2 CPU cores (issue 11): every method of one dataset (4 reconstruction + 2
# trained super-resolution methods + BCI) × 3 seeds in ≤ 2 h; `sh benchmarks/studies/study.sh`.
#
# Sizing (per-epoch costs measured on 2 AMD EPYC cores, AVX2 only, fp32; synth_face small: 804 train
# meshes, batch 16 → 51 steps per epoch; seconds per epoch at budget_scale 0.375):
#   quiet cores (one epoch each):   sis 8.5, lsa_small 7.3, feastnet 14, tdeform 12.8, sis_local 18.5
#   the study's own run (medians of 60 epochs each, cores shared with a niced test run for 67 of its
#   107 min): sis 13.2, lsa_small 10.3, feastnet 17.6, tdeform 16.6, sis_local 20.9, sis_wo_fusion 16.6
#   → 75 s (quiet) to 95 s (shared) for one epoch of all six, × 3 seeds = 225-285 s per study epoch;
#   20 epochs → 75-95 min of training, + ~5 min of evaluation (18 runs: 3-34 s each) and ~2 min of
#   data stages, report and process start-up. Measured: 6,415 s (107 min) for synth_face, shared.
#   synth_body is about the same size (1,250 vertices, 798 train meshes); its own run, nearly alone
#   (medians of 60 epochs): sis 7.2, lsa_small 9.2, feastnet 14.9, tdeform 22.4, sis_local 18.9,
#   sis_wo_fusion 10.8 → 83 s per epoch of all six; measured 5,903 s (98 min) in all.
# Convergence at 20 epochs (results/study/paper, the 2 %-over-the-last-20 % rule): the super-
#   resolution runs and FeaStNet converge in every seed; SIS (2.2-2.5 % in the last 4 epochs), LSA-small
#   (1.9-2.8 %) and TDeform (1.1-2.8 %) do not in every seed; on synth_body only TDeform converges in
#   every seed (a plateau), SIS in 1 of 3, LSA-small, FeaStNet and SIS local in none (2.2-6.1 %). 2 h on quiet cores allows at most ~29
#   epochs ((7,200 s − 7 min) / 225 s), and 28 do not suffice for SIS: a 28-epoch run (same total
#   decay) was at 1.90 mm val L2 at epoch 24 (20-epoch run: 2.42), still improving 0.7 % an epoch.
# Performance (issue 12): the malloc tunables (benchmarks/allocator.py) make full-size batch-64 steps
#   1.15-2.6× faster, but at this profile's size (small, batch 16, budget 0.375) two alternating rounds of
#   `python -m benchmarks.perf --size small --batch 16 --budget-scale 0.375` measured LSA-small +15 % and
#   the others within noise (its activations stay under glibc's 32 MB mmap threshold): the sizing stands.
# Budget: 0.375 × the paper's Table I counts (face 141.8K, body 205.1K decoder parameters) is the
#   smallest quarter-step scale at which no hidden layer of any method is narrower than 8 channels
#   (face LSA-small channels [70, 17, 17, 9]; at 0.25 it has a 5-channel layer): params.min_channels
#   refuses a narrower one.
# Schedule: the paper's schedule (lr ×0.98 a epoch for 200 epochs, 0.0176 in all) compressed into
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
