# @package _global_
# The preliminary task (Table 1: fixed block, fixed goal) from scratch on a laptop CPU.
# python -m trifinger_mj.train +experiment=quickstart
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
