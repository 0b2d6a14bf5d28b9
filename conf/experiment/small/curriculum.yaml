# @package _global_
defaults:
  - /experiment/small/baseline
  - override /curriculum: two_stage
curriculum:
  switch_at: [40000]
