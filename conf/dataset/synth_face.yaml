# Procedural COMA-like faces (SPEC §2.1): head with mouth + neck openings and two eyeballs.
name: synth_face
source: synthetic
kind: face               # face | body
size: small              # tiny | small | full
seed: 0                  # generator and split seed
split: runs              # interpolation | extrapolation | runs | sequences
test_fraction: 0.1
run_length: 10
test_expression: null    # for split=extrapolation: an expression name
val: random              # random (paper) | last (reference code)
val_size: 100            # capped at 10 % of train for small datasets
parts: null              # null: parts = connected components
nominal_vertices: 5023   # COMA vertex count, scales super-resolution point counts
