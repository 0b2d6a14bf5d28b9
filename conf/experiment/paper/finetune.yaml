# @package _global_
# Fine-tuning (Figures 5-8): python -m trifinger_mj.train +experiment=paper/finetune task=goal \
#   transfer=whole|policy 'transfer.source="runs/<pre-training run>/seed=0"'
defaults:
  - /experiment/paper/baseline
  - override /transfer: whole
