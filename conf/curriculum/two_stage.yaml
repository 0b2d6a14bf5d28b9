# Preliminary task, then the advanced task (the paper skips the intermediate stage).
# switch_at: env steps where the next stage starts; null splits total_steps evenly.
defaults:
  - none
  - _self_
name: two_stage
stages: [preliminary, advanced]
