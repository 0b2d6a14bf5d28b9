# @package _global_
# The default task: the paper's fixed push (fixed block and goal) set up to learn within minutes on a CPU,
# as the quickstart found (docs/learning.md). The reward, observation and success measure are the paper's.
# - 5 s episodes (125 steps at 25 Hz) instead of 10 s;
# - starts jittered by up to 0.02 rad per joint (paper_fixed_jitter), as the evaluation's start noise is;
# - each joint target moves at most 0.03 rad per env step (CausalWorld does not limit it).
defaults:
  - fixed
  - _self_
task:
  name: fixed_quick
  env:
    episode_seconds: 5.0
    max_target_step: 0.03
  stages:
    advanced: paper_fixed_jitter
