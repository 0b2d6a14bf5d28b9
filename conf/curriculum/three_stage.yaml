# Preliminary, intermediate, then advanced task (Table 1).
defaults:
  - none
  - _self_
name: three_stage
stages: [preliminary, intermediate, advanced]
