# Task 2: reconstruct every template vertex from a sparse subset of vertices (paper §III-C).
name: super_resolution
normalize: ${variant_settings.sr_normalize}  # paper: standardised; reference code: false (metres)
points: 1000           # nominal training input size (scaled by V / dataset.nominal_vertices)
subset: per_batch      # per_batch (reference code) | per_mesh
noise: 0.0             # σ in mm of Gaussian noise added to the input points
