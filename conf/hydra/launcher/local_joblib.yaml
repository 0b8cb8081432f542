# Local parallel sweeps: python -m benchmarks.train -m ... hydra/launcher=local_joblib
# Extends the plugin's schema `joblib` explicitly (a file named like it would be matched to it
# implicitly, which Hydra warns about in every job); `hydra/launcher=joblib` is the plugin's own.
defaults:
  - joblib
  - _self_

_target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
n_jobs: 2
backend: null
prefer: processes
require: null
verbose: 0
timeout: null
pre_dispatch: 2*n_jobs
batch_size: auto
temp_folder: null
max_nbytes: null
mmap_mode: r
