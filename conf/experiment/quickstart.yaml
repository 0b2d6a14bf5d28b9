# @package _global_
# The preliminary task (Table 1: fixed block, fixed goal) from scratch on a laptop CPU.
# python -m trifinger_mj.train +experiment=quickstart
# Two changes to the training set-up, none to the task (docs/learning.md):
# - 5 s episodes (125 steps at 25 Hz) instead of 10 s: measured to learn about twice as fast;
# - training starts jittered by up to 0.02 rad per joint (paper_fixed_jitter): a policy trained on the one
#   fixed start learns one open-loop trajectory and fails under the evaluation's 0.02 rad start noise.
# Evaluation is the paper's fixed task, with the fixed task's start-pose noise (task.eval_joint_noise).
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
total_steps: 800000
checkpoint_every: 20000
eval:
  every: 20000
  episodes: 30
