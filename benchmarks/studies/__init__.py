"""Studies beyond the pipeline: the converged study's summary (summary.py) and its scripts."""
