# @package _global_
# The paper's method as the paper describes it (default). Every key below is read by the config
# group that owns it (method/, task/, dataset/, train in config.yaml) through `variant_settings`;
# a command-line override of the owning key (e.g. method.fusion=none) still wins.
variant_name: paper
paths:
  variant_subdir: ""       # results of a non-default variant go to <results>/<variant>/
variant_settings:
  fourier_scale: pi        # Eq. 3: π·2^k
  fusion: paper            # Eq. 6: [ẑ, ẑ−z_k, λ] concatenated (sis_local only; sis_wo_fusion stays none)
  sr_layout: paper         # SIS local encoder/decoder widths = those solved for sis
  laplacian:               # per task: the paper's uniform Laplacian, L1, γ = 0.05 (both tasks)
    reconstruction: uniform_l1
    super_resolution: uniform_l1
  laplacian_weight: 0.05
  weight_decay:            # per task: 5e-5 (the reference code's value; the paper: "weight decay")
    reconstruction: 5.0e-5
    super_resolution: 5.0e-5
  no_decay: per_vertex     # SPEC §5: no decay on per-vertex parameters (LSA-Conv matrices, LSA-small coefficients)
  sr_normalize: true       # super-resolution on standardised coordinates
  body_parts: 6            # head, torso, 2 arms, 2 legs
