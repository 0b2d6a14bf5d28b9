# The paper's policy-only transfer: the actor only from transfer.source; critic and temperature start fresh,
# an empty replay buffer.
defaults:
  - none
  - _self_
name: policy_paper
mode: policy
zero_shot_episodes: 100     # the loaded agent before any update: the jump start
