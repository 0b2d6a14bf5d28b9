# @package _global_
# Within-task pre-training at CPU scale: the fixed push on CausalWorld's action interface, as the target
# tasks have it (quickstart_causalworld_actions: 5 s episodes, jittered starts, CPU-fast SAC). Its run
# directory, or its checkpoints/best.pt, is the transfer.source of small/finetune.
defaults:
  - /experiment/quickstart_causalworld_actions
agent:
  critic_layer_norm: false   # the small study's learner, as it was run (cpu_fast adopted layer norm on 2026-12-24)
