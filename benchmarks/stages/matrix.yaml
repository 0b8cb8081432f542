# The experiment matrix: which runs the DVC pipeline trains and the report expects.
# Read by dvc.yaml (`vars:`) and by benchmarks.report / benchmarks.stages.launch; the one place
# to add a dataset or method. Keys must not collide with params.yaml's top-level keys.
matrix:
  datasets: [synth_face, synth_body]
  # reconstruction (paper Table I)
  reconstruction_methods: [lsa_small, feastnet, tdeform, sis]
  # super-resolution (paper Figs.: SIS local vs BCI, ablation SIS w/o fusion)
  super_resolution_methods: [sis_local, sis_wo_fusion, bci]
  # where each run's folder lives: <runs>/<task>/<dataset>/<method>/
  runs: runs
