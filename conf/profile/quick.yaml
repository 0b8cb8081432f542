# @package _global_
# Default: the whole procedural pipeline (2 datasets x {sis, lsa_small, feastnet, tdeform} reconstruction
# + {sis_local, sis_wo_fusion} super-resolution + bci) in about 11-12 minutes on 2 idle CPU cores
# (measured per-epoch costs on synth_face-small: see benchmarks/train.py docstring / the report).
# Results are labelled "profile": "quick" in metrics.json; they are not the paper's numbers.
profile_name: quick
dataset:
  size: small
train:
  epochs: 2
params:
  budget_scale: 0.125
eval:
  dense_max_meshes: 64
