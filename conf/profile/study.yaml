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
# Convergence at 20 epochs, lr 1e-3 (the first study, results/study/*/README.md): most reconstruction runs
#   and the body's super-resolution runs were still improving 2-6 % in the last 4 epochs; a 28-epoch SIS
#   run was on course for ~3 %. Two changes followed, both measured on synth_body (seed 2, 20 epochs):
#   - lr 3e-3 (same shape, same total decay): best validation L2 SIS 8.41 → 6.48 mm, LSA-small 6.10 →
#     4.45, FeaStNet 15.26 → 8.27, SIS local (1,000 points) converged at 4.03 mm; no divergence, some
#     epoch-to-epoch noise in LSA-small's epochs 6-10. Still improving 3-5 % in the last 4 epochs.
#   - train.seed_workers: 3: the three seeds train at once in 1-thread processes (then each is
#     evaluated alone, so the inference timing sees a quiet machine): 1.32× (LSA-small) to 1.43×
#     (TDeform) the epochs per second of one 2-thread process, measured as 2-epoch / 1-epoch runs.
#   → 250 s / ~1.38 ≈ 181 s per study epoch (3 seeds × six trained methods) on the body; 32 epochs
#   ≈ 5,800 s of training + ~7 min of evaluation and stages ≈ 104 min (≤ 2 h with ~15 % for a
#   shared machine).
# Measured with this profile (synth_body, paper variant, `sh benchmarks/studies/study.sh paper synth_body`):
#   5,546 s in all; medians per epoch with the 3 seeds at once: sis 13.2, lsa_small 22.1, feastnet 25.8,
#   tdeform 43.1, sis_local 30.9, sis_wo_fusion 20.8 → 156 s per study epoch (1.6× the first profile's
#   250 s). Test L2 fell 36-71 % against 20 epochs at 1e-3; both super-resolution models converge in
#   every seed, the reconstruction methods still improve 3-7 % over their last 7 epochs (not converged:
#   results/study/README.md). 2 h would allow ~43 epochs at 156 s; a 43-epoch probe (seed 2, same lr and
#   total decay) left SIS still improving 3.0 %, LSA-small 6.8 % and FeaStNet 3.4 % over their last 9
#   epochs: not enough. A batch-8 probe (2× the optimiser steps, 3,200; same lr 3e-3 and schedule; seed 2,
#   `python -m benchmarks.train dataset=synth_body method=<m> task=reconstruction profile=study
#   'seeds=[2]' train.threads=1 train.batch_size=8`, two runs at a time): test L2 SIS 8.32 → 7.43 mm,
#   LSA-small 5.62 → 5.13, FeaStNet 11.39 → 9.90, TDeform 16.58 → 10.93 (−9 to −34 %, same ranking), but
#   the improvement over the last 7 epochs stays 2.4 / 7.1 / 3.3 / 5.4 % (batch 16: 2.4 / 4.7 / 3.2 / 4.9):
#   more steps lower the error, the tail's improvement follows the schedule, not the step count. Median
#   epoch at batch 8 (1 thread, two runs on the 2 cores): sis 8.2, lsa_small 10.0, feastnet 14.8,
#   tdeform 23.4 s. Not adopted (the committed study ran batch 16; a rerun is ~1.7 h per dataset).
#   A 120-epoch probe (3.75× the epochs, the same lr 3e-3 and total decay: lr_decay 0.96689; batch 16, seed
#   2, 1 thread, two runs at a time; `python -m benchmarks.train dataset=synth_body profile=study seeds=null
#   seed=2 train.threads=1 method=<m> task=reconstruction train.epochs=120 train.lr_decay=0.96689`):
#   test L2 SIS 8.32 → 5.04 mm, LSA-small 5.62 → 3.29, FeaStNet 11.39 → 8.47, TDeform 16.58 → 6.52, and
#   still improving 3.4 / 6.5 / 4.0 / 4.9 % over the last 24 epochs (the rule's window) — no closer to
#   2 % than at 32 or 43 epochs: the window and the schedule grow with the run, so a curve that keeps
#   falling like a power of the step count shows the same tail improvement at any length; only a curve
#   that flattens (as the super-resolution ones do) meets the rule. Median epochs (1 thread, two at a
#   time): sis 9.6, lsa_small 10.4, feastnet 16.6, tdeform 28.5 s → 120 epochs × 3 seeds of the four
#   reconstruction methods alone ≈ 3.3 h of the 2 cores per dataset, and not converged.
#   A higher rate (lr 1e-2, 32 epochs, same total decay, seed 2, 1 thread, two at a time; `… train.lr=1.0e-2`):
#   SIS test 8.32 → 7.60 mm, LSA-small 5.62 → 8.90 (worse), still improving 7.1 / 10.2 % over the last 7
#   epochs (3e-3: 3.2 / 7.0 %): further from the rule, not closer. 3e-3 stays.
#   A cosine schedule (`… train.lr_schedule=cosine`: 3e-3 annealed to 0 over the 32 epochs; seed 2, 1 thread,
#   two at a time): test L2 against the committed seed-2 runs SIS 8.12 → 7.23 mm, LSA-small 5.62 → 5.13,
#   FeaStNet 11.39 → 9.82, TDeform 16.58 → 11.67 (same ranking), but improving 4.9 / 12.1 / 5.7 / 7.6 % over
#   the last 7 epochs (exponential 3.5 / 7.0 / 4.3 / 6.5 %): the annealing falls inside the rule's window.
#   Median epochs 12.3 / 16.9 / 32.7 / 42.0 s. Not adopted: no closer to the rule, and the committed study
#   would need a full rerun (~3.5 h for both datasets).
# Performance (issue 12): the malloc tunables (benchmarks/allocator.py) make full-size batch-64 steps
#   1.15-2.6× faster, but at this profile's size (small, batch 16, budget 0.375) two alternating rounds of
#   `python -m benchmarks.perf --size small --batch 16 --budget-scale 0.375` measured LSA-small +15 % and
#   the others within noise (its activations stay under glibc's 32 MB mmap threshold): the sizing stands.
# Budget: 0.375 × the paper's Table I counts (face 141.8K, body 205.1K decoder parameters) is the
#   smallest quarter-step scale at which no hidden layer of any method is narrower than 8 channels
#   (face LSA-small channels [70, 17, 17, 9]; at 0.25 it has a 5-channel layer): params.min_channels
#   refuses a narrower one.
# Schedule: the paper's total decay (lr ×0.98 a epoch for 200 epochs, 0.0176 in all) compressed into
#   32 epochs: ×0.8814 a epoch from 3e-3 (3× the paper's rate: ~1,600 steps here against the paper's
#   hundreds of thousands); the last 20 % of the epochs (7) run at ≤ 4.6 % of the initial rate. Every
#   method gets the same epochs, batch and schedule.
# Precision: fp32. bf16 is not native on the AVX2 EPYCs (37-57× slower there, results/perf.md), and
#   a study committed from one machine must mean the same numbers on the next.
profile_name: study
seeds: [2, 3, 4]
paths:
  results: results/study/${variant_name}   # results/study/paper, results/study/reference
dataset:
  size: small
train:
  epochs: 32
  batch_size: 16
  lr: 3.0e-3
  lr_decay: 0.8814
  precision: fp32
  seed_workers: 3
params:
  budget_scale: 0.375
  min_channels: 8
eval:
  dense_max_meshes: 64
