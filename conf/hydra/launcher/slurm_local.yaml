# submitit's local executor: runs the SLURM path on this machine, for testing (hydra/launcher=slurm_local).
defaults:
  - submitit_local
timeout_min: 60
cpus_per_task: 1
gpus_per_node: 0
tasks_per_node: 1
mem_gb: 4
nodes: 1
