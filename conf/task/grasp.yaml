# @package _global_
# Pre-training for across-task transfer: close the fingers on the block from the push's start (Eqn 3).
defaults:
  - fixed
  - _self_
task:
  name: grasp
  env:
    task: grasp
    reward: null
