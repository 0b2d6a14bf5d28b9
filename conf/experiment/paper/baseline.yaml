# @package _global_
# Learning from scratch on a target task (pick it: task=size, task=goal or task=mass).
defaults:
  - /experiment/paper/pretrain_fixed
  - override /task: size
total_steps: 3000000
checkpoint_every: 100000
