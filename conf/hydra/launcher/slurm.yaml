# SLURM through submitit: hydra/launcher=slurm (pip install -e ".[slurm]"). A preempted job writes a
# checkpoint on SIGTERM; a requeued job reruns the same command and resumes from its run directory.
defaults:
  - submitit_slurm
timeout_min: 1440
cpus_per_task: 2
gpus_per_node: 0
tasks_per_node: 1
mem_gb: 16
nodes: 1
partition: null
array_parallelism: 64
signal_delay_s: 120
max_num_timeout: 3
