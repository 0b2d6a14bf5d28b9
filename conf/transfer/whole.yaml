# Actor, critic (and target) and temperature from transfer.source (a run directory or checkpoint), with
# the source run's replay buffer sampled 50/50 beside the new data and 5 k env steps of critic-only updates
# first: the setting that kept a competent source's level on its own task and on random mass
# (docs/transfer.md). whole_paper is the paper's pipeline (the networks only, fresh Adam, empty buffer).
defaults:
  - none
  - _self_
name: whole
mode: whole
replay: true
critic_warmup: 5000
zero_shot_episodes: 100     # the loaded agent before any update: the jump start
