# A study of seconds, for the tests (tests/test_study.py): one task, two seeds, 200 env steps per run of
# 1 s episodes (25 env steps), tiny networks, two evaluation episodes per split. It learns nothing; it runs
# every part of the machinery: pre-training, a fine-tuning run after its source, evaluation, export and the
# report, with its runs launched as -m sweeps (two seeds per joblib call; the tests run the default
# `launch: runs` too).
#   python -m trifinger_mj.study tiny --runs /tmp/tiny/runs --results /tmp/tiny/results --docs /tmp/tiny/docs
name: tiny
description: the machinery on a study of seconds
seeds: [0, 1]
population: false
source_seed: same
launcher: local
launch: sweeps
jobs: 2
overrides:
  - task.env.max_target_step=0.03
  - agent.lr=0.001
  - agent.lr_final=0.0001
  - task.env.episode_seconds=1.0
  - agent.hidden_sizes=[32,32]
  - agent.batch_size=32
  - agent.learning_starts=50
  - agent.buffer_size=1000
  - agent.device=cpu
  - eval.episodes=1
  - eval.every=100
  - log_every=50
  - checkpoint_every=100
  - quiet=true
pretrain:
  fixed:
    overrides: [+experiment=small/pretrain_fixed]
    total_steps: 200
tasks:
  goal:
    total_steps: 200
conditions:
  scratch:
    overrides: [+experiment=small/baseline]
  whole:
    overrides: [+experiment=small/finetune, transfer=whole]
    source: fixed
evaluation:
  episodes: 2
  seed: 20000
results:
  bin_episodes: 2
  max_rows: 250
report:
  name: study_tiny
  window: 2
rate:
  steps_per_s: 200
  eval_steps_per_s: 1000
  startup_s: 5
