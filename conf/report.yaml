# Settings of the report's statistics (benchmarks/comparisons.py, benchmarks/claims.py; issue 10).
# Not part of the training config: changing them reruns only the DVC report stage
# (`dvc exp run -S 'conf/report.yaml:compare.on_par_rel=0.1'`).
compare:
  bootstrap: 10000    # paired-bootstrap resamples (over test meshes, nested over seeds)
  seed: 0             # bootstrap generator seed
  level: 0.95         # confidence level of every interval
  on_par_rel: 0.05    # "on par" (claim C3): |paired diff| within this fraction of the pair's mean L2, and not significant
  min_seeds: 2        # a claim needs this many seeds, else "inconclusive: single seed"
  # Comparisons beside the paper's: [task, metric, method A, method B] (metric: l2_mm; time_s for
  # reconstruction), e.g. [[reconstruction, l2_mm, mine, lsa_small]]. A method of none of the paper's
  # pairs is compared with SIS (reconstruction) or SIS local (super-resolution) without being listed.
  extra_pairs: []
