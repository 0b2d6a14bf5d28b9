# @package _global_
defaults:
  - /experiment/small/pretrain_fixed
  - override /task: grasp
total_steps: 30000
checkpoint_every: 10000
eval:
  every: 10000
