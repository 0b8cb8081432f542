"""Training, evaluation, report and perf tools (Hydra apps) of sisbench."""
from benchmarks.layout import register_resolvers as _register_resolvers

_register_resolvers()   # conf/config.yaml's hydra.run.dir uses ${seed_folder:...} (benchmarks/layout.py)
