# Train on the task's advanced stage (the target) from the start.
name: none
stages: [advanced]
switch_at: null
adaptive: false
threshold: 0.8
window: 20
max_stage_steps: null
