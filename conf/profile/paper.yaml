# @package _global_
# SPEC §5 exactly: full-size data, full decoder budgets, 200 epochs, batch 64.
profile_name: paper
dataset:
  size: full
train:
  epochs: 200
  batch_size: 64
  lr: 1.0e-3
  lr_decay: 0.98
  weight_decay: 5.0e-5
  steps_per_epoch: null
params:
  budget_scale: 1.0
eval:
  batch_size: 64
