# @package _global_
# Task 1: block length, width and height drawn independently (the goal follows the block).
# Table 1's range is [0.015, 0.095] m; the paper's text says [0.035, 0.095]: task.stages.advanced=size_advanced_text
defaults:
  - fixed
  - _self_
task:
  name: size
  stages:
    preliminary: paper_fixed
    intermediate: size_intermediate
    advanced: size_advanced
  ood: size_ood
eval:
  initial_joint_noise: 0.0
