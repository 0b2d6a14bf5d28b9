# @package _global_
# The quickstart with the joint targets rate-limited to 0.03 rad per env step (0.75 rad/s):
# python -m trifinger_mj.train +experiment=quickstart_rate_limited
# Not CausalWorld's action interface (targets jump freely there); reward, observation and success measure
# are the paper's. Without the limit the agents learn a full-torque strike whose outcome is chaotic; with
# it they learn a push that ends on the goal more often (docs/learning.md, "A rate limit on the joint targets").
defaults:
  - /experiment/quickstart
  - _self_
task:
  env:
    max_target_step: 0.03
