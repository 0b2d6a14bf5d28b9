# @package _global_
# Across-task pre-training: grasping (Eqn 3), about a tenth of the fixed-push pre-training.
defaults:
  - /experiment/paper/pretrain_fixed
  - override /task: grasp
total_steps: 100000
checkpoint_every: 20000
eval:
  every: 20000
