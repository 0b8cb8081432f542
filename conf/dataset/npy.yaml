# Neural3DMM arrays (what the reference code consumes): <root>/train.npy, test.npy (N,V,3) + template.obj.
name: npy
source: npy
kind: face               # face | body: picks nominal_vertices below (COMA's 5023, DFAUST's 6890)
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
nominal_vertices: ${.nominal_by_kind.${.kind}}   # scales the super-resolution point counts
nominal_by_kind: {face: 5023, body: 6890}
