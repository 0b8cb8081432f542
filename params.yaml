seed: 2
seeds: null
out_dir: null
profile_name: quick
sphere_map: auto
downloads:
  coma:
    root: null
    template: null
    labels: null
    part_names: null
  dfaust:
    root: null
    template: null
    labels: null
    part_names: null
  npy:
    root: null
    template: null
    labels: null
    part_names: null
paths:
  data: data
  runs: runs
  results: results
  prepared: data/prepared/synth_face-small
  sphere: data/sphere/synth_face-small
  hierarchy: data/hierarchy/synth_face-small
  variant_subdir: ''
train:
  epochs: 5
  batch_size: 16
  lr: 0.001
  lr_decay: 0.98
  lr_schedule: exponential
  lr_min: 0.0
  weight_decay: 5.0e-05
  no_decay: per_vertex
  laplacian: uniform_l1
  laplacian_weight: 0.05
  device: auto
  deterministic: true
  threads: null
  seed_workers: 1
  steps_per_epoch: null
  max_steps: null
  stop_after_epoch: null
  progress: auto
  precision: fp32
params:
  count: decoder
  budget_scale: 0.125
  budget: null
  min_channels: null
eval:
  batch_size: 64
  checkpoint: best
  timing_repeats: 5
  timing_warmup: 1
  sr_points:
  - 500
  - 1000
  - 1500
  sr_repeats: 4
  converged:
    window: 0.2
    min_rel_improvement: 0.02
  dense: true
  dense_levels: 1
  dense_max_meshes: 64
  dense_upsample_methods:
  - bci
dataset:
  name: synth_face
  source: synthetic
  kind: face
  size: small
  seed: 0
  split: runs
  test_fraction: 0.1
  run_length: 10
  test_expression: null
  val: random
  val_size: 100
  parts: null
  nominal_vertices: 5023
method:
  _target_: methods.sis.SIS
  name: sis
  latent: 64
  n_freqs: 10
  fourier_scale: pi
  depths: null
  widths: null
  width: null
  width_ratios: null
  activation: gelu
  family: face
  budget: null
  budget_scale: 0.125
  count: decoder
task:
  name: reconstruction
  normalize: true
variant_name: paper
variant_settings:
  fourier_scale: pi
  fusion: paper
  sr_layout: paper
  laplacian:
    reconstruction: uniform_l1
    super_resolution: uniform_l1
  laplacian_weight: 0.05
  weight_decay:
    reconstruction: 5.0e-05
    super_resolution: 5.0e-05
  no_decay: per_vertex
  sr_normalize: true
  body_parts: 6
