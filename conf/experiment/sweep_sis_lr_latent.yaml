# @package _global_
# Example sweep: SIS learning rate × latent size.
#   python -m benchmarks.train -m +experiment=sweep_sis_lr_latent hydra/launcher=local_joblib
# Jobs go to <paths.runs>/sweeps/sweep_sis_lr_latent/<profile>/<job number>/ (overrides in .hydra/overrides.yaml,
# the sweep's parameter table in multirun.yaml); the report names it sweep_sis_lr_latent_<profile>.
defaults:
  - override /method: sis

hydra:
  sweep:
    dir: ${paths.runs}/sweeps/sweep_sis_lr_latent/${profile_name}
    subdir: ${hydra.job.num}
  sweeper:
    params:
      train.lr: 1e-3,3e-4
      method.latent: 32,64
