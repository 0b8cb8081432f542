"""Small helpers run by dvc.yaml stages (see benchmarks/stages/launch.py)."""
