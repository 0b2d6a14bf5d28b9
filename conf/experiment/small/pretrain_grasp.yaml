# @package _global_
# Across-task pre-training at CPU scale: grasping from the push's start, with the quickstart's set-up.
defaults:
  - /experiment/small/baseline
  - override /task: grasp
total_steps: 30000
checkpoint_every: 10000
eval:
  every: 10000
