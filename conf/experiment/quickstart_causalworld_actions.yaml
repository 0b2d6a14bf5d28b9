# @package _global_
# The quickstart on CausalWorld's action interface: joint targets jump freely, SB3's constant lr of 3e-4.
# python -m trifinger_mj.train +experiment=quickstart_causalworld_actions
# The agents learn a full-torque strike whose outcome is chaotic in the start pose: 0.77-0.92 in five seeds
# (docs/learning.md). This is the pre-training run of the fine-tuning presets (small/pretrain_fixed), whose
# target tasks keep CausalWorld's interface too. Two changes to the training set-up, none to the task:
# - 5 s episodes (125 steps at 25 Hz) instead of 10 s: measured to learn about twice as fast;
# - training starts jittered by up to 0.02 rad per joint (paper_fixed_jitter): a policy trained on the one
#   fixed start learns one open-loop trajectory and fails under the evaluation's 0.02 rad start noise.
# Evaluation is the paper's fixed task, with the fixed task's start-pose noise (eval.initial_joint_noise).
defaults:
  - override /task: fixed
  - override /curriculum: none
  - override /transfer: none
  - override /agent: cpu_fast
task:
  env:
    episode_seconds: 5.0
  stages:
    advanced: paper_fixed_jitter
agent:  # SB3's constant rate, where cpu_fast falls from 1e-3 to 1e-4
  lr: 0.0003
  lr_final: null
total_steps: 800000
checkpoint_every: 20000
eval:
  every: 20000
  episodes: 30
