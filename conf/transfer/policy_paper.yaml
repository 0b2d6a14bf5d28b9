# The paper's policy-only transfer: the actor only from transfer.source; critic and temperature start fresh,
# an empty replay buffer.
defaults:
  - none
  - _self_
name: policy_paper
mode: policy
