# @package _global_
# Within-task pre-training at CPU scale: the quickstart run (fixed task, 5 s episodes, jittered starts,
# CPU-fast SAC). Its run directory, or its checkpoints/best.pt, is the transfer.source of small/finetune.
defaults:
  - /experiment/quickstart
