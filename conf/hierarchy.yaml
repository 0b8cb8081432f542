# python -m data_pipelines.hierarchy mesh=<template mesh> out=<dir> [overwrite=true]
# Mesh hierarchy (SPEC §3.4): quadric half-edge-collapse decimation, D/U matrices, K=9 neighbourhoods.
defaults:
  - override hydra/job_logging: disabled
  - override hydra/hydra_logging: disabled
  - _self_

mesh: ???            # template mesh (.ply/.obj/.off/.stl)
out: ???             # output directory (must be absent or empty unless overwrite=true)
factors: [4, 4, 4, 4]
min_vertices: 16     # stop before a level would have fewer vertices
overwrite: false

hydra:
  output_subdir: null
  run:
    dir: .
