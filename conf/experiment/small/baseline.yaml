# @package _global_
# Learning from scratch on a target task at CPU scale (task=goal by default; task=size or task=mass):
# the quickstart's training set-up (25 Hz control, 5 s episodes, CPU-fast SAC) on the task's advanced stage.
defaults:
  - override /task: goal
  - override /curriculum: none
  - override /transfer: none
  - override /agent: cpu_fast
agent:
  critic_layer_norm: false   # the small study's learner, as it was run (cpu_fast adopted layer norm on 2026-12-24)
task:
  env:
    episode_seconds: 5.0     # as small/pretrain_fixed, whose agents are transferred
total_steps: 100000
checkpoint_every: 25000
eval:
  every: 25000
  episodes: 20
