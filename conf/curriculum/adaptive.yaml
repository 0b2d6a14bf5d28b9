# Advance when the success rate over the last `window` episodes reaches `threshold`, or after
# `max_stage_steps` env steps in a stage as a fallback. Not in the paper.
defaults:
  - none
  - _self_
name: adaptive
stages: [preliminary, intermediate, advanced]
adaptive: true
threshold: 0.8
window: 20
max_stage_steps: null
