# Root config shared by every entry point (prepare, train, evaluate, report, params).
# Groups mirror the code: dataset/ (data_pipelines), method/ (methods), task/, profile/.
# _self_ comes first so that the profile (applied last) can override train/params/eval/dataset.size.
defaults:
  - _self_
  - dataset: synth_face
  - method: sis
  - task: reconstruction
  - profile: quick
  - variant: paper    # paper | reference (the author's code: conf/variant/reference.yaml)

seed: 2
# Multi-seed: seeds=[2,3,4] runs each seed into <run dir>/seed<k>/ and reports mean + 95 % CI.
seeds: null
# Output folder of train/evaluate; null = Hydra's run dir (hydra.run.dir) or the cwd outside Hydra.
out_dir: null
# Set by the profile; copied into metrics.json as "profile".
profile_name: custom

# Sphere map the parameterize stage builds (its map_method, conf/parameterize.yaml): auto = the paper's
# conformal map (best flip-free Choi/cMCF candidate); balanced = that map, then area-corrected
# (data_pipelines/balanced.py); choi | cmcf. Train runs refuse a sphere map built with another value.
sphere_map: auto

# Where the real datasets lie, for a DVC run over several at once (benchmarks/stages/launch.py passes
# downloads.<dataset>.<key> as dataset.<key> to that dataset's stages): dvc exp run
# -S downloads.coma.root=/data/COMA_data -S downloads.dfaust.root=… with matrix datasets [coma, dfaust].
# null = not given. Not part of any run's identity (the data is checked by content, not by path).
downloads:
  coma: {root: null, template: null, labels: null, part_names: null}
  dfaust: {root: null, template: null, labels: null, part_names: null}
  npy: {root: null, template: null, labels: null, part_names: null}

paths:
  data: data
  # Run folders (benchmarks/layout.py): <runs>/<profile>/<dataset>-<size>/<task>/<method>/seed<k>/
  runs: runs
  # The report's tables and plots; the quick profile (committed) writes results/ itself.
  results: results/${profile_name}${paths.variant_subdir}
  prepared: ${paths.data}/prepared/${dataset.name}-${dataset.size}
  sphere: ${paths.data}/sphere/${dataset.name}-${dataset.size}
  hierarchy: ${paths.data}/hierarchy/${dataset.name}-${dataset.size}

# SPEC §5 (the paper's values; profiles shorten epochs).
train:
  epochs: 200
  batch_size: 64
  lr: 1.0e-3
  lr_decay: 0.98          # StepLR gamma, step 1 epoch
  lr_schedule: exponential  # exponential (× lr_decay a epoch, SPEC §5) | cosine (to lr · lr_min over train.epochs; lr_decay unused)
  lr_min: 0.0             # cosine only: the last rate as a fraction of lr
  weight_decay: ${variant_settings.weight_decay.${task.name}}   # coupled Adam decay (SPEC §5: 5e-5)
  no_decay: ${variant_settings.no_decay}   # per_vertex (SPEC §5) | reference (the code's `adjweight`): exempt parameters
  laplacian: ${variant_settings.laplacian.${task.name}}   # uniform_l1 | combinatorial_l2 | off (variant: per task)
  laplacian_weight: ${variant_settings.laplacian_weight}  # γ
  device: auto            # auto = cuda if available else cpu
  deterministic: true
  threads: null           # torch.set_num_threads; null = torch default
  seed_workers: 1         # with seeds=[…]: train that many seeds at once, in processes of threads // seed_workers threads
  steps_per_epoch: null   # cap on optimisation steps per epoch (test profile)
  max_steps: null         # cap on total optimisation steps (then evaluate)
  stop_after_epoch: null  # stop (without evaluating) after this epoch: simulates an interruption
  progress: auto          # tqdm bars: auto (only on a TTY) | true | false
  precision: fp32         # fp32 | bf16: forward/backward under bf16 autocast (benchmarks/fastpath.py); eval stays fp32

# Parameter counting / budgets (the methods engineer adds keys here).
params:
  count: decoder          # decoder | total
  budget_scale: 1.0
  budget: null            # absolute decoder (or total) target; null = paper budget × budget_scale
  min_channels: null      # refuse any method whose hidden layers would be narrower (profile=study: 8)

eval:
  batch_size: 64
  checkpoint: best        # best | last: which checkpoint evaluate() scores
  timing_repeats: 5        # ≥ 5 for a timing verdict in the comparisons (benchmarks/comparisons.py MIN_TIMING_REPEATS)
  timing_warmup: 1
  sr_points: [500, 1000, 1500]   # nominal SR input sizes (scaled by V / dataset.nominal_vertices)
  sr_repeats: 4           # SR input draws per test mesh and point count (paired: same for every method)
  converged:              # a run is converged when val L2 improved by < min_rel_improvement over the last window of its epochs
    window: 0.2
    min_rel_improvement: 0.02
  dense: true             # arbitrary-resolution error on synthetic datasets
  dense_levels: 1         # midpoint subdivision levels of the template faces
  dense_max_meshes: 256   # dense error on at most this many test meshes (evenly spaced)
  dense_upsample_methods: [bci]   # continuous methods scored by upsampling their template output

hydra:
  run:
    # benchmarks/layout.py: seed<k>/ for one seed; a multi-seed run (seeds=[…]) is the method folder itself
    dir: ${paths.runs}/${profile_name}/${dataset.name}-${dataset.size}/${task.name}/${hydra:runtime.choices.method}/${seed_folder:${seed},${seeds}}
  sweep:
    dir: ${paths.runs}/sweeps/${hydra.job.config_name}/${profile_name}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  callbacks:
    refuse_other_sweep:   # a multirun into another sweep's folder: refused before multirun.yaml is rewritten
      _target_: benchmarks.sweep_guard.RefuseOtherSweep
    sweep_outcomes:       # a failed job of a -m sweep: its error shown and recorded (<job>/job_outcome.json), the
      _target_: benchmarks.sweep_guard.SweepOutcomes   # other jobs run; at the end a summary, exit status 1
