"""Data pipelines: raw source → prepared dataset → parts → sphere map → hierarchy → samplers."""
