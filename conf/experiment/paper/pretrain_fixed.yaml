# @package _global_
# Within-task pre-training at the paper's scale: the preliminary task with CausalWorld's SAC baseline
# (skip_frame 3, 833-step episodes). Its run directory is the transfer.source of paper/finetune.
defaults:
  - override /task: fixed
  - override /curriculum: none
  - override /transfer: none
  - override /agent: causalworld
task:
  env:
    skip_frame: 3
total_steps: 1000000
checkpoint_every: 100000
eval:
  every: 100000
  episodes: 100
