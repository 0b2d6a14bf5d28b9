# Across tasks from grasp sources that grasp: small_ln's random-goal comparison (Fig 8, claims 12 and 13)
# with its grasp pre-training given 100 scripted still-grasp episodes, sampled beside its own data and
# cloned (demos.episodes=100 demos.clone_weight=1.0; docs/transfer.md "Shown the still grasp"), so that
# the source grasps (grasp success 1.00, 0.00, 0.99, 1.00, 0.53 at 100 k) where small_ln's did not (0.024).
#   python -m trifinger_mj.study small_ln_grasp        (run small_ln first: the rest are copies of its runs)
# `continues: small_ln` with `new_runs`: the grasp sources and the two across-task conditions are trained
# here; scratch, whole and policy on random goal (and the fixed sources) are small_ln's finished runs,
# copied. Every other setting is small_ln's, so the only difference from small_ln's across-task runs is
# the source.
# Registered on 2026-12-24 (sixth sitting, docs/research_log.md) before any of the across-task runs, after
# the grasp sources (the registered runs of results/grasp_demos) and all of small_ln had been seen:
# - primary, per mode: across-task here against small_ln's across-task (a grasping against a non-grasping
#   source), the late training curve (last 30 % of 150 k), Welch 5 vs 5, two-sided at 0.05 (compare_with);
# - secondary: the paper's claims 12 and 13 (across-task "very similar" to within-task), judged by the
#   study's rules as in small_ln, and each transferred agent's zero-shot level (the jump start).
name: small_ln_grasp
description: small_ln's across-task fine-tuning on random goal from grasp sources that grasp (scripted demonstrations)
continues: small_ln
new_runs: [pretrain/grasp, goal/across_whole, goal/across_policy]
seeds: [0, 1, 2, 3, 4]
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
  grasp:                   # trained here: small_ln's grasp pre-training shown the scripted still grasp
    overrides: [+experiment=small/pretrain_grasp, demos.episodes=100, demos.clone_weight=1.0]
    total_steps: 100000
tasks:
  goal:
    overrides: [transfer.actor_anchor=0]
    total_steps: 150000
conditions:
  scratch:
    overrides: [+experiment=small/baseline]
  whole:
    overrides: [+experiment=small/finetune, transfer=whole, transfer.anchor_fade_steps=90000]
    source: fixed
  policy:
    overrides: [+experiment=small/finetune, transfer=policy]
    source: fixed
  across_whole:
    overrides: [+experiment=small/finetune, transfer=whole, transfer.anchor_fade_steps=90000]
    source: grasp
  across_policy:
    overrides: [+experiment=small/finetune, transfer=policy]
    source: grasp
evaluation:
  episodes: 100
  seed: 20000
results:
  bin_episodes: 4
  max_rows: 250
report:
  name: study_small_ln_grasp
  baseline: scratch
  window: 20
  late_from: 0.7
  ttt_of_baseline: 0.8
  early_fraction: 0.3
  drop_span: 5000
  relative_margin: 0.2
  compare_with: small_ln   # each condition beside small_ln's: across-task from the non-grasping sources
  registered: >-
    the endpoints, verdict rules and margins are small_ln's; this study's primary comparison (each
    across-task condition against small_ln's, the late curve, Welch 5 vs 5 at 0.05) was registered on
    2026-12-24 (docs/research_log.md, sixth sitting) before any of its across-task runs, after the grasp
    sources' held-out evaluation and all of small_ln had been seen.
rate:
  steps_per_s: 215
  eval_steps_per_s: 1000
  population_speedup: 1.4
  startup_s: 10
