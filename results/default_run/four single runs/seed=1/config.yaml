eval:
  every: 10000
  episodes: 10
  seed: 10000
  initial_joint_noise: 0.02
task:
  name: fixed_quick
  env:
    task: push
    reward: paper
    intervention_space: paper
    skip_frame: 10
    episode_seconds: 5.0
    max_target_step: 0.03
    observe_context: []
  stages:
    preliminary: paper_fixed
    intermediate: paper_fixed
    advanced: paper_fixed_jitter
  ood: paper_fixed
curriculum:
  name: none
  stages:
  - advanced
  switch_at: null
  adaptive: false
  threshold: 0.8
  window: 20
  max_stage_steps: null
transfer:
  name: none
  mode: none
  source: null
  warmup_with_policy: true
agent:
  name: cpu_fast
  gamma: 0.99
  tau: 0.005
  lr: 0.001
  lr_final: 0.0001
  batch_size: 128
  buffer_size: 1000000
  hidden_sizes:
  - 128
  - 128
  learning_starts: 1000
  updates_per_step: 0.5
  alpha: 1.0
  learn_alpha: true
  target_entropy: null
  timeout_as_terminal: false
  device: auto
  cuda_graph: false
seed: 1
total_steps: 200000
checkpoint_every: 20000
log_every: 1000
save_replay: false
torch_threads: 1
quiet: false
population: 1
out_dir: runs_eq/single
