# @package _global_
# Curricula (Figures 9-13): preliminary then advanced stage; the paper's switch points are read as
# thousands of env steps (its axis says 800, 1200, 1800). Sweep them:
#   python -m trifinger_mj.train -m +experiment=paper/curriculum task=size \
#     'curriculum.switch_at=[800000],[1200000],[1800000]' seed=0,1,2
# Three stages: curriculum=three_stage 'curriculum.switch_at=[400000,1200000]'
defaults:
  - /experiment/paper/baseline
  - override /curriculum: two_stage
curriculum:
  switch_at: [1200000]
