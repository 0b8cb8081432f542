# Procedural DFAUST-like bodies (SPEC §2.1): closed humanoid with per-vertex part labels.
name: synth_body
source: synthetic
kind: body
size: small              # tiny | small | full
seed: 0
split: runs              # interpolation | extrapolation | runs | sequences
test_fraction: 0.1
run_length: 10
test_expression: null    # for split=extrapolation: a motion name
val: random              # random (paper) | last (reference code)
val_size: 100
parts: ${variant_settings.body_parts}  # 6 (paper) | 10 (reference code: hands and feet separate)
nominal_vertices: 6890   # DFAUST vertex count
