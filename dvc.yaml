# sisbench pipeline: prepare → parameterize → hierarchy → train (reconstruction, super-resolution) → report.
#
# Configuration: params.yaml is the composition of conf/ (Hydra). `dvc repro` uses the committed
# one; `dvc exp run -S 'profile=paper'` (and queued sweeps) let DVC recompose it first
# (.dvc/config: hydra.enabled). Every stage runs through benchmarks/stages/launch.py, which turns
# params.yaml into the Hydra overrides of the stage's entry point (profile=<profile_name> plus
# every leaf changed from conf/'s defaults) and prints the exact command; see its docstring.
# The matrix (datasets, methods per task) lives in benchmarks/stages/matrix.yaml. Folders follow
# benchmarks/layout.py: runs in ${paths.runs}/<profile>/<dataset>-<size>/<task>/<method>/ (where a
# standalone benchmarks.train of the same config writes too), tables and plots in ${paths.results}
# (results/ for the quick profile, results/<profile>/ for the others).
# Resume: the launcher trains in ${paths.runs}/.inprogress/… (outside every output, keyed by a
# digest of the stage's deps and command) and moves the run into the output when it ends, so a
# killed stage rerun with the same inputs continues from checkpoints/last.pt.
# Commands run `sh benchmarks/stages/python` (the active venv, else .venv/, else `python`), so
# `.venv/bin/dvc repro` works without activating the venv.
vars:
  - benchmarks/stages/matrix.yaml

stages:
  prepare:
    foreach: ${matrix.datasets}
    do:
      cmd: sh benchmarks/stages/python -m benchmarks.stages.launch prepare dataset=${item}
      deps:
        - benchmarks/stages/launch.py
        - data_pipelines/prepare.py
        - data_pipelines/prepared.py
        - data_pipelines/splits.py
        - data_pipelines/sources
        - data_pipelines/synthetic
        - data_pipelines/mesh_io.py
        - conf/dataset/${item}.yaml
      params:   # prepare reads only cfg.dataset and cfg.paths (downloads: the real datasets' dataset.*)
        - dataset
        - downloads
        - paths
      outs:
        - ${paths.data}/prepared/${item}-${dataset.size}

  parameterize:
    foreach: ${matrix.datasets}
    do:
      cmd: sh benchmarks/stages/python -m benchmarks.stages.launch parameterize dataset=${item}
      deps:
        - benchmarks/stages/launch.py
        - data_pipelines/parameterize.py
        - data_pipelines/spherical.py
        - data_pipelines/balanced.py
        - data_pipelines/untangle.py
        - data_pipelines/synthetic/__init__.py
        - data_pipelines/holes.py
        - data_pipelines/topology.py
        - data_pipelines/mesh_io.py
        - conf/parameterize.yaml
        - ${paths.data}/prepared/${item}-${dataset.size}
      params:
        - paths
        - sphere_map
      outs:
        - ${paths.data}/sphere/${item}-${dataset.size}

  hierarchy:
    foreach: ${matrix.datasets}
    do:
      cmd: sh benchmarks/stages/python -m benchmarks.stages.launch hierarchy dataset=${item}
      deps:
        - benchmarks/stages/launch.py
        - data_pipelines/hierarchy.py
        - data_pipelines/mesh_io.py
        - conf/hierarchy.yaml
        - ${paths.data}/prepared/${item}-${dataset.size}
      params:
        - paths
      outs:
        - ${paths.data}/hierarchy/${item}-${dataset.size}

  # Parameter counts and budget-solved widths of every method (SPEC §4.8) → results/tables/params.*
  count_params:
    foreach: ${matrix.datasets}
    do:
      cmd: sh benchmarks/stages/python -m benchmarks.stages.launch count_params dataset=${item}
      deps:
        - benchmarks/stages/launch.py
        - benchmarks/layout.py
        - benchmarks/__init__.py
        - benchmarks/params.py
        - benchmarks/rundata.py    # the rebuild hint of a missing prepared dataset
        - methods
        - data_pipelines/cli.py
        - data_pipelines/errors.py
        - data_pipelines/mesh_io.py
        - data_pipelines/prepared.py
        - data_pipelines/hierarchy.py
        - data_pipelines/topology.py
        - data_pipelines/parameterize.py
        - data_pipelines/spherical.py
        - data_pipelines/holes.py
        - data_pipelines/sources
        - data_pipelines/synthetic
        - conf/dataset/${item}.yaml
        - conf/method
        - ${paths.data}/prepared/${item}-${dataset.size}
        # sphere.npz, not the folder: its quality.json holds the map's wall time (SPEC §3.3), and a rebuild
        # that gives the same map must not retrain every run
        - ${paths.data}/sphere/${item}-${dataset.size}/sphere.npz
        - ${paths.data}/hierarchy/${item}-${dataset.size}
      params:
        - params.yaml:
      outs:
        - ${paths.runs}/${profile_name}/${item}-${dataset.size}/params
        # the same file, in git: `benchmarks.report --runs ${paths.results}/runs` reads it
        - ${paths.results}/runs/${item}-${dataset.size}/params/params.json:
            cache: false

  # Task 1, reconstruction (paper Table I): only this task's valid dataset × method pairs.
  train_reconstruction:
    matrix:
      dataset: ${matrix.datasets}
      method: ${matrix.reconstruction_methods}
    cmd: sh benchmarks/stages/python -m benchmarks.stages.launch train dataset=${item.dataset} method=${item.method} task=reconstruction
    deps:
      - benchmarks/stages/launch.py
      - benchmarks/layout.py
      - benchmarks/__init__.py
      - benchmarks/train.py
      - benchmarks/evaluate.py
      - benchmarks/metrics.py
      - benchmarks/timing.py
      - benchmarks/runtime.py
      - benchmarks/allocator.py
      - benchmarks/batches.py
      - benchmarks/fastpath.py
      - benchmarks/rundata.py
      - benchmarks/settings.py
      - benchmarks/curves.py
      - methods
      - data_pipelines/cli.py
      - data_pipelines/errors.py
      - data_pipelines/mesh_io.py
      - data_pipelines/prepared.py
      - data_pipelines/sampling.py
      - data_pipelines/hierarchy.py
      - data_pipelines/parameterize.py
      - data_pipelines/spherical.py
      # loaded while the run reads its data: the source check (prepare, sources/), the synthetic
      # generator (dense ground truth), what parameterize imports
      - data_pipelines/prepare.py
      - data_pipelines/splits.py
      - data_pipelines/topology.py
      - data_pipelines/holes.py
      - data_pipelines/sources
      - data_pipelines/synthetic
      - conf/dataset/${item.dataset}.yaml
      - conf/method/${item.method}.yaml
      - conf/task/reconstruction.yaml
      - ${paths.data}/prepared/${item.dataset}-${dataset.size}
      - ${paths.data}/sphere/${item.dataset}-${dataset.size}/sphere.npz
      - ${paths.data}/hierarchy/${item.dataset}-${dataset.size}
    params:
      - params.yaml:      # all of it: the launcher forwards any changed key to the run
    outs:
      - ${paths.runs}/${profile_name}/${item.dataset}-${dataset.size}/reconstruction/${item.method}
    metrics:
      - ${paths.results}/runs/reconstruction/${item.dataset}/${item.method}/metrics.json:
          cache: false

  # Task 2, super-resolution (paper Figs.: SIS vs BCI, ablation): only this task's valid dataset × method pairs.
  train_super_resolution:
    matrix:
      dataset: ${matrix.datasets}
      method: ${matrix.super_resolution_methods}
    cmd: sh benchmarks/stages/python -m benchmarks.stages.launch train dataset=${item.dataset} method=${item.method} task=super_resolution
    deps:
      - benchmarks/stages/launch.py
      - benchmarks/layout.py
      - benchmarks/__init__.py
      - benchmarks/train.py
      - benchmarks/evaluate.py
      - benchmarks/metrics.py
      - benchmarks/timing.py
      - benchmarks/runtime.py
      - benchmarks/allocator.py
      - benchmarks/batches.py
      - benchmarks/fastpath.py
      - benchmarks/rundata.py
      - benchmarks/settings.py
      - benchmarks/curves.py
      - methods
      - data_pipelines/cli.py
      - data_pipelines/errors.py
      - data_pipelines/mesh_io.py
      - data_pipelines/prepared.py
      - data_pipelines/sampling.py
      - data_pipelines/hierarchy.py
      - data_pipelines/parameterize.py
      - data_pipelines/spherical.py
      # loaded while the run reads its data: the source check (prepare, sources/), the synthetic
      # generator (dense ground truth), what parameterize imports
      - data_pipelines/prepare.py
      - data_pipelines/splits.py
      - data_pipelines/topology.py
      - data_pipelines/holes.py
      - data_pipelines/sources
      - data_pipelines/synthetic
      - conf/dataset/${item.dataset}.yaml
      - conf/method/${item.method}.yaml
      - conf/task/super_resolution.yaml
      - ${paths.data}/prepared/${item.dataset}-${dataset.size}
      - ${paths.data}/sphere/${item.dataset}-${dataset.size}/sphere.npz
      - ${paths.data}/hierarchy/${item.dataset}-${dataset.size}
    params:
      - params.yaml:      # all of it: the launcher forwards any changed key to the run
    outs:
      - ${paths.runs}/${profile_name}/${item.dataset}-${dataset.size}/super_resolution/${item.method}
    metrics:
      - ${paths.results}/runs/super_resolution/${item.dataset}/${item.method}/metrics.json:
          cache: false

  report:
    cmd: >-
      sh benchmarks/stages/python -m benchmarks.report --runs ${paths.runs}/${profile_name}
      --out ${paths.results} --data ${paths.data} --size ${dataset.size}
    deps:
      - benchmarks/report.py
      - benchmarks/tables.py
      - benchmarks/plots.py
      - benchmarks/paper.py
      - benchmarks/layout.py
      - ${paths.runs}/${profile_name}
      - benchmarks/comparisons.py
      - benchmarks/claims.py
      - benchmarks/curves.py
      - benchmarks/plots_compare.py
      - benchmarks/sweep_guard.py
      - benchmarks/__init__.py
      - data_pipelines/errors.py
      - data_pipelines/mesh_io.py
      - methods                      # methods.budget's tolerance (the ‡ of an off-budget run)
      - data_pipelines/sampling.py   # the points the sampler draws (super-resolution table)
      - ${paths.data}/sphere
      - ${paths.data}/prepared
    params:
      - paths.data
      - paths.runs
      - paths.results
      - profile_name
      - dataset.size
      - conf/report.yaml:   # the comparisons' bootstrap, CI level, "on par" band, seeds a claim needs
          - compare
    outs:
      - ${paths.results}/tables/comparisons.csv:
          cache: false
      - ${paths.results}/tables/comparisons.md:
          cache: false
      - ${paths.results}/claims.csv:
          cache: false
      - ${paths.results}/claims.md:
          cache: false
      - ${paths.results}/plots/learning_curves.pdf:
          cache: false
      - ${paths.results}/tables/table1.csv:
          cache: false
      - ${paths.results}/tables/table1.md:
          cache: false
      - ${paths.results}/tables/table1.tex:
          cache: false
      - ${paths.results}/tables/super_resolution.csv:
          cache: false
      - ${paths.results}/tables/super_resolution.md:
          cache: false
      - ${paths.results}/tables/super_resolution.tex:
          cache: false
      - ${paths.results}/tables/parameterization_quality.csv:
          cache: false
      - ${paths.results}/tables/parameterization_quality.md:
          cache: false
      - ${paths.results}/tables/per_part.csv:
          cache: false
      - ${paths.results}/tables/per_part.md:
          cache: false
      - ${paths.results}/tables/params.csv:
          cache: false
      - ${paths.results}/tables/params.md:
          cache: false
      - ${paths.results}/plots/super_resolution.pdf:
          cache: false
      - ${paths.results}/plots/ablation.pdf:
          cache: false
      - ${paths.results}/plots/qualitative.pdf:
          cache: false
      - ${paths.results}/plots/spherical.pdf:
          cache: false
      - ${paths.results}/README.md:
          cache: false
    plots:   # images: `dvc plots show` only embeds them; the figures are made by matplotlib
      - ${paths.results}/plots/super_resolution.png:
          cache: false
      - ${paths.results}/plots/ablation.png:
          cache: false
      - ${paths.results}/plots/qualitative.png:
          cache: false
      - ${paths.results}/plots/spherical.png:
          cache: false
      - ${paths.results}/plots/learning_curves.png:
          cache: false

# Learning curves of every trained run (DVCLive, benchmarks/curves.py): the train stages copy each
# run's dvclive/plots/metrics/*.tsv (train_loss, val_l2_mm, lr, epoch_s per epoch) to
# results/curves/<task>/<dataset>/<method>[/seed<k>]/; `dvc plots show` / `dvc plots diff` read them.
plots:
  - results/curves:
      x: step
