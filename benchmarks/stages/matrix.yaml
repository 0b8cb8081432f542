# The experiment matrix: which runs the DVC pipeline trains (read by dvc.yaml `vars:`). The report
# does not read it: it finds runs by their metrics.json (benchmarks/report.py discover_runs), so a
# run trained by hand into the runs root appears in the tables too. Keys must not collide with
# params.yaml's top-level keys. Run folders: benchmarks/layout.py (paths.runs in conf/config.yaml).
matrix:
  datasets: [synth_face, synth_body]
  # reconstruction (paper Table I)
  reconstruction_methods: [lsa_small, feastnet, tdeform, sis]
  # super-resolution (paper Figs.: SIS local vs BCI, ablation SIS w/o fusion)
  super_resolution_methods: [sis_local, sis_wo_fusion, bci]
