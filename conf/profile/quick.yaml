# @package _global_
# Default: the whole procedural pipeline (2 datasets x {sis, lsa_small, feastnet, tdeform} reconstruction
# + {sis_local, sis_wo_fusion} super-resolution + bci) in about 12-14 minutes on 2 idle CPU cores.
# Measured per-epoch costs on synth_face-small at batch 16 (2 idle cores): sis 4.5 s, lsa_small 4.0 s,
# tdeform 5.5 s, feastnet 17.4 s, sis_local 10.9 s; ~90 s per epoch for all 12 trained runs, plus
# ~4-5 min of process start-up, data stages and evaluation. Batch 16 (paper: 64) so that the few
# epochs still give ~250 optimiser steps per run. Results are labelled "profile": "quick" in
# metrics.json; they are not the paper's numbers.
profile_name: quick
paths:
  results: results${paths.variant_subdir}   # the committed results/ (other profiles: results/<profile>/)
dataset:
  size: small
train:
  epochs: 5
  batch_size: 16
params:
  budget_scale: 0.125
eval:
  dense_max_meshes: 64
