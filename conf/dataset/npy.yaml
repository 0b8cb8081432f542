# Neural3DMM arrays (what the reference code consumes): <root>/train.npy, test.npy (N,V,3) + template.obj.
name: npy
source: npy
kind: face               # face | body (sets the nominal vertex count below accordingly)
size: full
root: ???
template: null           # default: <root>/template.obj
labels: null             # optional .npy of per-vertex part labels
part_names: null
seed: 0
split: given             # given | interpolation | runs | sequences
test_fraction: 0.1
run_length: 10
test_expression: null
val: random              # random (paper) | last (reference code)
val_size: 100
parts: null
nominal_vertices: 5023   # 6890 for body-like data
