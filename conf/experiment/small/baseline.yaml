# @package _global_
defaults:
  - /experiment/small/pretrain_fixed
  - override /task: goal
total_steps: 300000
