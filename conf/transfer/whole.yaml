# Actor, critic (and target) and temperature from transfer.source (a run directory or checkpoint), with
# the source run's replay buffer sampled 50/50 beside the new data, 5 k env steps of critic-only updates
# first, and then a KL term to the loaded actor that holds it near (weight 1 x mean|Q|, falling to 0.1 over
# 10 k env steps and held there): the setting that kept a competent source's level on its own task, on
# random mass and on random size (docs/transfer.md). whole_paper is the paper's pipeline (the networks only,
# fresh Adam, empty buffer).
defaults:
  - none
  - _self_
name: whole
mode: whole
replay: true
critic_warmup: 5000
actor_anchor: 1.0
anchor_steps: 10000
anchor_final: 0.1
zero_shot_episodes: 100     # the loaded agent before any update: the jump start
