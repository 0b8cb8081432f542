# @package _global_
# Seconds-scale runs for the test-suite: tiny data, a few steps, small decoders.
profile_name: test
dataset:
  size: tiny
train:
  epochs: 2
  batch_size: 16
  steps_per_epoch: 2
params:
  budget_scale: 0.05
eval:
  batch_size: 16
  timing_repeats: 3
  dense_max_meshes: 8
