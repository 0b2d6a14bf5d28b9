# @package _global_
# The preliminary task (Table 1: fixed block, fixed goal) from scratch on a laptop CPU, within the hour.
# python -m trifinger_mj.train +experiment=quickstart
# quickstart_causalworld_actions (5 s episodes, jittered starts, cpu_fast) plus two changes; the reward,
# observation and success measure stay the paper's (docs/learning.md, "The quickstart"):
# - each joint target moves at most 0.03 rad per env step (0.75 rad/s), which CausalWorld does not limit:
#   without it the agents learn a full-torque strike whose outcome is chaotic; with it, a push that steers;
# - the learning rate falls linearly from 1e-3 to 1e-4 over the run: a faster climb, and a steadier end.
defaults:
  - /experiment/quickstart_causalworld_actions
  - _self_
task:
  env:
    max_target_step: 0.03
agent:
  lr: 0.001
  lr_final: 0.0001
