# @package _global_
# The paper's comparisons at a scale this 2-core CPU finishes: 25 Hz control, CPU-fast SAC.
defaults:
  - override /task: fixed
  - override /curriculum: none
  - override /transfer: none
  - override /agent: cpu_fast
total_steps: 300000
checkpoint_every: 25000
eval:
  every: 25000
  episodes: 20
