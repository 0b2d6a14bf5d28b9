# @package _global_
# Task 2: goal position in cylindrical coordinates from (0, -pi, 0.0375) to (0.15, pi, 0.0375), yaw in [-pi, pi].
defaults:
  - fixed
  - _self_
task:
  name: goal
  stages:
    preliminary: paper_fixed
    intermediate: goal_intermediate
    advanced: goal_advanced
  ood: goal_ood
eval:
  initial_joint_noise: 0.0
