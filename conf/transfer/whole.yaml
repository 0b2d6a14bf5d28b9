# Actor, critic (and target) and temperature from transfer.source (a run directory or checkpoint).
defaults:
  - none
  - _self_
name: whole
mode: whole
