# Cluster sweeps: python -m benchmarks.train -m ... hydra/launcher=slurm \
#   hydra.launcher.partition=<p> hydra.launcher.timeout_min=<min> ...
# A job that hits its time limit can be requeued (max_num_timeout) and resumes from last.pt.
# Extends the plugin's schema `submitit_slurm` explicitly (a file named like it would be matched to it
# implicitly, which Hydra warns about in every job); `hydra/launcher=submitit_slurm` is the plugin's own.
defaults:
  - submitit_slurm
  - _self_

_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 240
cpus_per_task: 8
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
partition: null
qos: null
comment: null
constraint: null
exclude: null
gres: null
cpus_per_gpu: null
gpus_per_task: null
mem_per_gpu: null
mem_per_cpu: null
account: null
signal_delay_s: 120
max_num_timeout: 3
additional_parameters: {}
array_parallelism: 64
setup: null
