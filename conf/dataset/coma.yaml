# COMA registered meshes: <root>/<subject>/<expression>/<expression>.<6-digit frame>.ply (SPEC §2.2).
name: coma
source: coma
kind: face
size: full
root: ???                # folder holding the subject folders
template: null           # optional template mesh; default: the first mesh (sorted paths)
seed: 0
split: interpolation     # interpolation (peers) | extrapolation | runs | sequences
test_fraction: 0.1
run_length: 10
test_expression: null    # for split=extrapolation, e.g. bareteeth
val: random              # random (paper) | last (reference code)
val_size: 100
labels: null             # optional .npy of per-vertex part labels; default: connected components
part_names: null
parts: null
nominal_vertices: 5023
