# @package _global_
# Task 3: block mass in [0.015, 0.5] kg, hidden from the agent (context-unaware).
defaults:
  - fixed
  - _self_
task:
  name: mass
  stages:
    preliminary: paper_fixed
    intermediate: mass_intermediate
    advanced: mass_advanced
  ood: mass_ood
eval:
  initial_joint_noise: 0.0
