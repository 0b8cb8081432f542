# @package _global_
# The author's public code (SPEC §9, shared notes reference_code.md §§3-8): every difference in the
# method and its training at once — fusion mixer (learned 4×4 slot mixer, §4.2), raw metres in
# super-resolution (task.normalize=false, §1.2), the code's losses (reconstruction: L1 only;
# super-resolution: 20·L1 + ‖(D−A)(x̂−x)‖₂, i.e. L1 + 0.05·combinatorial L2 Laplacian with the decay
# scaled to match, §6), the code's weight-decay exemptions (§6), Fourier scale 2π·2^k (§3.1), 10 body
# parts (hands and feet separate, §2), the code's SIS decoder depths (head and torso D5) and its
# super-resolution encoder/decoder layout (§4.1) scaled to the profile's budget (methods/sis_local.py
# `reference_layout`).
# Not set, so that both variants train and test on the same meshes and score them the same way: the
# data protocol (dataset.split, dataset.val: the code's last-100 validation), TDeform's input
# (method.base / method.input_scale: not in the reference study), the training subsets (task.subset:
# per_batch, the code's, in both variants) and the profile's epochs and schedule (the code: 300 epochs, constant SR rate).
# Each is its own key (README "Paper or reference code"); add them on the command line to go further.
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
  weight_decay:
    reconstruction: 5.0e-5
    # the code's 5e-5 acts on 20·L1 + Lap; Adam's step ignores the loss's scale but not the coupled
    # decay's share of the gradient, so on the loss divided by 20 the same decay is 5e-5 / 20
    super_resolution: 2.5e-6
  no_decay: reference      # the code exempts what it names `adjweight`: LSA-small's shared bases, not its per-vertex coefficients
  sr_normalize: false
  body_parts: 10
