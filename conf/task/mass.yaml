# Task 3: block mass in [0.015, 0.5] kg, hidden from the agent (context-unaware).
defaults:
  - fixed
  - _self_
name: mass
stages:
  preliminary: paper_fixed
  intermediate: mass_intermediate
  advanced: mass_advanced
eval_joint_noise: 0.0
ood: mass_ood
