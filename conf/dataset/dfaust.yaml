# DFAUST registrations (SPEC §2.2): HDF5 datasets <subject>_<sequence> (V,3,T) + shared 'faces'.
name: dfaust
source: dfaust
kind: body
size: full
root: ???                # folder holding the HDF5 files
files: [registrations_f.hdf5, registrations_m.hdf5]
template: null           # optional template mesh; default: frame 0 of the first sequence
labels: ???              # .npy of 6890 per-vertex part ids (null: no labels)
part_names: null         # optional names, indexed by label value
seed: 0
split: sequences         # ours: whole sequences to test | runs | interpolation | extrapolation
test_fraction: 0.1
run_length: 10
test_expression: null    # for split=extrapolation: a motion name, e.g. jumping_jacks
val: random              # random (paper) | last (reference code)
val_size: 100
parts: ${variant_settings.body_parts}  # 6 (paper) | 10 (reference code); null: as labelled
nominal_vertices: 6890
