"""Benchmark applications: train, evaluate, report, params, perf."""
