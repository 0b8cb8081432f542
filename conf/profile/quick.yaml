# @package _global_
# Default: the whole procedural pipeline in about 12 minutes on 2 CPU cores.
# Results are labelled "profile": "quick" in metrics.json; they are not the paper's numbers.
profile_name: quick
dataset:
  size: small
train:
  epochs: 8
params:
  budget_scale: 0.125
