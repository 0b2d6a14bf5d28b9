# The actor only from transfer.source; critic and temperature start fresh.
defaults:
  - none
  - _self_
name: policy
mode: policy
