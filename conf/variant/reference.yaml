# @package _global_
# The author's public code (SPEC §9, shared notes reference_code.md §§3-8), every difference at once:
#   fusion mixer (learned 4×4 slot mixer, §4.2), raw metres in super-resolution (task.normalize=false,
#   §1.2), the code's losses (reconstruction: L1 only; super-resolution: 20·L1 + ‖(D−A)(x̂−x)‖₂, i.e.
#   L1 + 0.05·combinatorial L2 Laplacian, §6), Fourier scale 2π·2^k (§3.1), 10 body parts (hands and
#   feet separate, §2), and the code's super-resolution encoder/decoder layout (§4.1) scaled to the
#   profile's budget (methods/sis_local.py `reference_layout`).
# Data, runs and results live apart from the paper variant's: the 10-part body is other data.
variant_name: reference
paths:
  data: data/reference
  runs: runs/reference
  variant_subdir: /reference
variant_settings:
  fourier_scale: 2pi
  fusion: mixer
  sr_layout: reference
  laplacian:
    reconstruction: "off"
    super_resolution: combinatorial_l2
  laplacian_weight: 0.05   # the code's 20·L1 + Lap, divided by 20
  sr_normalize: false
  body_parts: 10
