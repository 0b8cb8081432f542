# submitit's local executor (same code path as the cluster, on this machine).
# Extends the plugin's schema `submitit_local` explicitly (a file named like it would be matched to it
# implicitly, which Hydra warns about in every job); `hydra/launcher=submitit_local` is the plugin's own.
defaults:
  - submitit_local
  - _self_

_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 60
cpus_per_task: 1
gpus_per_node: 0
tasks_per_node: 1
mem_gb: null
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
