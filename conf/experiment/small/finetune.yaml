# @package _global_
# python -m trifinger_mj.train +experiment=small/finetune transfer=whole|policy 'transfer.source="..."'
defaults:
  - /experiment/small/baseline
  - override /transfer: whole
