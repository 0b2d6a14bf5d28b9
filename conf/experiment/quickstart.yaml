# @package _global_
# The preliminary task (Table 1: fixed block, fixed goal) from scratch on a laptop CPU.
# python -m trifinger_mj.train +experiment=quickstart
# 5 s episodes (125 steps at 25 Hz) instead of 10 s: measured to reach a rolling training fractional
# success of 0.9 in about 280 k env steps and 20 minutes, where 10 s episodes reached 0.63 in 45 minutes
# (docs/learning.md). Everything else is the paper's task.
defaults:
  - override /task: fixed
  - override /curriculum: none
  - override /transfer: none
  - override /agent: cpu_fast
task:
  env:
    episode_seconds: 5.0
total_steps: 400000
checkpoint_every: 25000
eval:
  every: 25000
  episodes: 20
