# Random size given twice the budget: small_ln's scratch, whole and policy runs on task 1 trained on from
# 150 k to 300 k env steps (python -m trifinger_mj.study small_ln_long; docs/study_small_ln_long.md).
# `continues: small_ln`: each run here starts as small_ln's finished run of the same settings (run that study
# first), copied into runs/study/small_ln_long/ and extended: replay buffer, optimiser and learning-rate
# position carried on (lr_final's schedule is spread over the new length from 150 k, so it stays at 1e-4);
# the anchor has let go by 105 k. The sources are small_ln's. Every setting but the budget is small_ln's, so
# its folders are found by name; a changed setting finds none and the study says so.
# Registered on 2026-12-24 (fourth sitting) before any of its runs (docs/research_log.md), after small_ln's
# 150 k results had been seen (whole +0.048, p = 0.16; policy +0.034, p = 0.22 over 10 seeds):
# - primary, per fine-tuning mode: each seed's final 100-episode in-distribution evaluation at 300 k minus
#   its own zero-shot level, one-sample t over the 10 seeds, two-sided at alpha = 0.01: a third look at random
#   size's build question after the two at 150 k (0.0294 each, 5 % together), so the family's error is at
#   most 6 % (Bonferroni). At 150 k's spread (0.11 per seed) it finds a mean gain of about 0.14 80 % of the time.
# - secondary: whole and policy against scratch at 300 k (the claims, Welch 10 vs 10), and each condition
#   beside itself at 150 k (compare_with: small_ln).
name: small_ln_long
description: small_ln's random-size runs (scratch, whole, policy; 10 seeds) trained on from 150 k to 300 k env steps
continues: small_ln
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
population: true
source_seed: same
launcher: local
launch: runs
jobs: 2
overrides:                 # small_ln's, unchanged (its folders are found by these)
  - task.env.max_target_step=0.03
  - agent.lr=0.001
  - agent.lr_final=0.0001
  - eval.every=10000
  - eval.episodes=10
  - torch_threads=1
  - save_replay=true
  - transfer.zero_shot_episodes=100
  - agent.critic_layer_norm=true
pretrain:
  fixed:                   # small_ln's sources (not trained here)
    overrides: [+experiment=small/pretrain_fixed, stop_at=0.9]
    total_steps: 600000
tasks:
  size:
    overrides: [task.stages.advanced=size_advanced_text]
    total_steps: 300000    # small_ln's 150 000, doubled
conditions:
  scratch:
    overrides: [+experiment=small/baseline]
  whole:
    overrides: [+experiment=small/finetune, transfer=whole, transfer.anchor_fade_steps=90000]
    source: fixed
  policy:
    overrides: [+experiment=small/finetune, transfer=policy]
    source: fixed
evaluation:
  episodes: 100
  seed: 20000
results:
  bin_episodes: 8          # 2400 episodes of a 300 k run -> 300 rows, cut to 250 below
  max_rows: 250
report:
  name: study_small_ln_long
  baseline: scratch
  window: 20
  late_from: 0.7           # the last 30 % of 300 k: 210-300 k
  ttt_of_baseline: 0.8
  early_fraction: 0.3
  drop_span: 5000
  relative_margin: 0.2
  own_start_alpha: 0.01    # the primary test's level (above)
  compare_with: small_ln
  registered: >-
    the endpoints, verdict rules and margins are small_ln's; this study's primary endpoint (final evaluation
    at 300 k minus each seed's zero-shot level, one-sample t over 10 seeds at alpha = 0.01) was registered on
    2026-12-24 (docs/research_log.md, fourth sitting) before any of its runs, after small_ln's 150 k results
    had been seen.
rate:
  steps_per_s: 215
  eval_steps_per_s: 1000
  population_speedup: 1.4
  startup_s: 10
