# The paper's study at laptop scale: python -m trifinger_mj.study small   (--dry-run lists it, --status)
# Every claim of Wang and Jin's section 5 on the three target tasks, 5 seeds per condition, in about 8 hours
# on a 2-core laptop (two one-thread jobs side by side); it resumes, so it spans several sittings, and what
# is already exported to results/small/ counts as done. It writes runs/study/small/, results/small/ (kept in
# the repository) and docs/study.md.
#
# What every run shares (`overrides`), and why:
# - the quickstart's action interface and learning-rate schedule (task.env.max_target_step=0.03,
#   agent.lr=0.001 agent.lr_final=0.0001: docs/learning.md): on the fixed push they turned a chaotic strike
#   into a steered push (0.98 against 0.82 after 60 min) and, on the random-goal task, from-scratch runs
#   evaluated at 0.34 / 0.48 after 100 k / 200 k steps where CausalWorld's interface gave 0.13 at 100 k.
#   They apply to every run, pre-training included: a transferred agent must act on the interface it
#   learned on, so the fixed-push pre-training here is the quickstart, trained until it succeeds (stop_at).
# - evaluations during training every 10 k steps on 10 episodes of the target task: a target-task curve
#   for curricula too (their training curve shows the easier stage first).
#
# Budgets (env steps) and the wall-time arithmetic. A population of 3 seeds in one one-thread process
# trained about 100 env steps/s per member (300/s per process, evaluations during training included) in
# this study's first run (2026-12-17), with 2 such processes side by side:
#   pre-training  fixed push  5 seeds to stop_at=0.9, capped at 600 k (70-130 k on 2026-12-20: one population
#                             of 5 stopped after 20 min beside another job; 120-200 k in the first run)
#                 grasp       5 seeds x 100 k =   500 k   (the paper's tenth of the push grasps nothing here)
#   target tasks  size 7 + goal 7 + mass 6 = 20 conditions x 5 seeds = 100 runs x 150 k = 15,000 k
#   training      16,700 k / (2 x 300/s)                                   = about 7 h 45 min
#   final evaluation 100 x 2 splits + 10 x 1 split, 100 episodes, about 20 s per run = 20 min
#   total about 8 h (--dry-run prints its estimate with the fixed push at its cap, so more; --status the
#   time left from the measured rate). A job starts as soon as what it fine-tunes from has finished, so the
#   other core trains the baselines and curricula while the fixed push pre-trains.
# Which conditions: only those a claim names, on the tasks it names them (trifinger_mj/study/claims.py):
# 2-stage switches at 800 / 1200 / 1800 on task 1, 1200 on task 2, 400 and 800 on task 3.
# Why 150 k on the target tasks: at 100 k the from-scratch baselines (3 seeds, 100 episodes) reached only
# 0.01-0.11 on random size, 0.14-0.25 on random goal and 0.10-0.28 on random mass, too near the floor to
# tell strategies apart; 200 k would not fit the 10 hours at 5 seeds. Random size uses the paper's text's range, edges
# from 3.5 cm (size_advanced_text): with Table 1's 1.5 cm it hardly learned in calibration.
# Switch points are fractions of the budget: the paper's 800 / 1200 / 1800 and 400 + 1200 of 3 M.
name: small
description: every claim of the paper's section 5 at laptop scale, 5 seeds
seeds: [0, 1, 2, 3, 4]
population: true           # one process per condition trains its 5 seeds (population=5); false: a run per seed
# Seed K of a fine-tuning condition starts from seed K of its pre-training run: each seed then replicates
# the whole pipeline (pre-training and fine-tuning), so a lucky or unlucky source agent cannot decide a
# verdict alone and the intervals carry the pre-training's spread. Costs 2 more runs per pre-training.
source_seed: same
launcher: local            # hydra/launcher=local (joblib); slurm for a cluster
launch: runs               # one launcher call per run, `jobs` at a time (no idle core at a sweep's tail)
jobs: 2
overrides:
  - task.env.max_target_step=0.03
  - agent.lr=0.001
  - agent.lr_final=0.0001
  - eval.every=10000
  - eval.episodes=10
  - torch_threads=1
  - save_replay=true       # a run stopped mid-way (a sitting ends) resumes exactly, its replay buffer included
  - transfer.zero_shot_episodes=100   # every run's jump start: its agent on the target task before any update
pretrain:
  fixed:                   # within-task source: the paper's preliminary task, trained until it succeeds
    overrides: [+experiment=small/pretrain_fixed, stop_at=0.9]
    total_steps: 600000    # the cap: stop_at=0.9 ended seed 0 at 240 k (0.946 on 100 held-out episodes)
  grasp:                   # across-task source: grasping from the push's start (Eqn 3)
    overrides: [+experiment=small/pretrain_grasp]
    # Not the paper's tenth of the push: at 20 k (2026-12-18, 3 seeds) the agents touched the block with
    # 0.1-1.2 fingertips at the end; at 100 k with 1.0-2.5, one seed holding all three on it for 72 % of the
    # steps; none kept the block still (moved 12-15 cm): grasp success 0.00 (docs/transfer.md#sources).
    total_steps: 100000
tasks:
  size:                    # task 1, context-aware; the paper's text's range [0.035, 0.095]
    overrides: [task.stages.advanced=size_advanced_text]
    total_steps: 150000
  goal:                    # task 2, context-aware
    # Fine-tuning here without the anchor that transfer=whole / policy bring: it keeps a source that is
    # competent on the target (zero-shot 0.33 on random size, 0.86 on random mass), but the fixed-push source
    # knows one goal (0.11 here) and the grasp source pushes nothing (0.01), and an anchor holds them there:
    # 0.09 and 0.03 after 20 k steps where the same runs without it reached 0.21 and 0.17 (docs/transfer.md).
    # Decided from those zero-shot levels, before this study's runs. Runs without a transfer ignore it.
    overrides: [transfer.actor_anchor=0]
    total_steps: 150000
  mass:                    # task 3, the mass hidden from the agent
    total_steps: 150000
conditions:
  # The conditions the claims name (trifinger_mj/study/claims.py), each only on the tasks whose claims need it.
  scratch:                 # the baseline (Figs 5-13)
    overrides: [+experiment=small/baseline]
  # transfer=whole / policy bring the source's replay buffer and warm the critic up first (conf/transfer/,
  # docs/transfer.md); transfer=whole_paper / policy_paper are the paper's pipeline. Since 2026-12-20
  # transfer=policy builds a layer-normalised fresh critic and its anchor lets go (fades out by about 105 k).
  # Since 2026-12-22 its temperature is learned throughout (anchor_holds_temperature=false; 3 seeds of
  # bench finetune, docs/transfer.md), adopted with a confirmatory test written before these runs: on random
  # size, the late endpoint of this policy condition against the held-temperature one exported at a6a332f
  # (results/finetune/study_policy_fade_hold/size), Welch's t 5 vs 5, two-sided 5 %, reverted if lower. On
  # random goal (no anchor) the temperature rule does nothing, so its exports stand (config.ANCHOR_SETTINGS).
  # Whole-model transfer keeps the held floor: its critic is the source's, trained without layer norm.
  whole:                   # whole-model fine-tuning (Figs 5-7)
    overrides: [+experiment=small/finetune, transfer=whole]
    source: fixed
  policy:                  # policy-only fine-tuning (Figs 5-7)
    overrides: [+experiment=small/finetune, transfer=policy]
    source: fixed
  across_whole:            # across-task fine-tuning from grasping (Fig 8)
    overrides: [+experiment=small/finetune, transfer=whole]
    source: grasp
    tasks: [goal]
  across_policy:
    overrides: [+experiment=small/finetune, transfer=policy]
    source: grasp
    tasks: [goal]
  # 2-stage curricula at the paper's 400 / 800 / 1200 / 1800 of 3 M (Figs 10, 12a, 13a)
  two_stage_400:           # task 3's best (section 5.2: the advanced task before the first is mastered)
    overrides: [+experiment=small/curriculum]
    switch_at: [0.13]
    tasks: [mass]
  two_stage_early:         # 800: too early on task 1; the drop that the 3-stage softens on task 3
    overrides: [+experiment=small/curriculum]
    switch_at: [0.27]
    tasks: [size, mass]
  two_stage_middle:        # 1200: task 1's best; the 2-stage curriculum the claims of task 2 name
    overrides: [+experiment=small/curriculum]
    switch_at: [0.4]
    tasks: [size, goal]
  two_stage_late:          # 1800: too late on task 1
    overrides: [+experiment=small/curriculum]
    switch_at: [0.6]
    tasks: [size]
  three_stage:             # preliminary, intermediate, advanced at 400 and 1200 of 3 M (Figs 9, 12, 13)
    overrides: [+experiment=small/curriculum, curriculum=three_stage]
    switch_at: [0.13, 0.4]
evaluation:                # python -m trifinger_mj.evaluate RUN --splits in,ood --episodes 100 --seed 20000
  episodes: 100
  seed: 20000              # held out: the evaluations during training use seeds from 10000
results:
  bin_episodes: 4          # 800 episodes of a 100 k run -> 200 rows of curve.csv
  max_rows: 250
report:
  name: study              # docs/study.md, docs/images/study_*.png
  baseline: scratch
  window: 20               # episodes in the rolling mean (time to threshold, recovery after a switch)
  # The claims' endpoints, fixed before the runs (trifinger_mj/study/claims.py names each claim's):
  late_from: 0.7           # late: the training curve's mean over the last 30 % of the budget, after every switch
  ttt_of_baseline: 0.8     # time to threshold: to 0.8 x the baseline's mean late level, from the first target-task step
  early_fraction: 0.3      # early evaluations: the evaluations during training in the first 30 % of the budget
  drop_span: 5000          # drop at a switch: the curve's mean over 5 k env steps before it minus the 5 k after
  relative_margin: 0.2     # "no gain", "matches", "not worse", "no drop": within 20 % of the reference's mean
  registered: >-
    the endpoints, verdict rules and margins were fixed at commit b707795 (2026-12-18), after a 3-seed pilot
    of this study had been seen (its report: git show 8c8141d:docs/study.md); every run reported here was
    trained after that. Amended on 2026-12-20, after the 5-seed results of random size and random goal had
    been seen, in two ways that each remove a verdict the construction decided rather than choose between
    outcomes: a time to threshold from above the threshold is not testable, and two drops are compared with a
    margin relative to the level before the switch instead of to a drop near 0.
rate:                      # assumed until runs of this study have measured it
  steps_per_s: 215          # a one-thread single run beside another job (3 x 100/s in a population, / 1.4)
  eval_steps_per_s: 1000
  population_speedup: 1.4
  startup_s: 10
