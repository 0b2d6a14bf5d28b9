# The small study again with layer-normalised critics in every run, sources included:
#   python -m trifinger_mj.study small_ln   (--dry-run lists it, --status; docs/study_small_ln.md)
# Everything else is conf/study/small.yaml's (its comments say why each setting is what it is); the two
# departures, and why, registered on 2026-12-24 before any run of this study:
# - agent.critic_layer_norm=true in every run (RLPD's layer-normalised critic): from scratch it learned random
#   goal +0.17 better in 10 minutes (3 seeds, p = 0.029; docs/learning.md), and in the small study only
#   policy-only transfer had it (its fresh critic), so part of policy-only's gain over scratch may be the
#   critic. Here every condition, the sources too, has it: the comparisons between conditions are clean of it.
# - whole-model transfer's anchor fades to 0 as policy-only's does (anchor_fade_steps=90000, let go at about
#   105 k): the small study held it at 0.1 because the sources' critics were not layer-normalised (the
#   released actor collapsed without it, docs/transfer.md); here they are, so the whole model may build on
#   what it loads, which the small study's whole-model did not (final minus zero-shot -0.04 / +0.29 / -0.02).
# Registered before the runs (the claims, endpoints, margins and tests are small's, unchanged):
# - primary, for fine-tuning (issue 24): each fine-tuning condition's final 100-episode in-distribution
#   evaluation minus its own seed's zero-shot level ("fine-tuning against its own start"), one-sample t over
#   5 seeds, two-sided 5 %: "builds" if the mean is above 0 and p < 0.05, "keeps" if not significantly below.
# - secondary, for the learner: each condition's final in-distribution evaluation here against the same
#   condition of results/small (report: compare_with; Welch's t, 5 vs 5, two-sided 5 %), read as what layer
#   norm (and, for whole-model, the fade) changes; the from-scratch targets (random goal 0.5, random mass 0.6
#   in distribution within 150 k env steps) read off this study's baselines.
# - seeds 0-4, as small; the order of the runs: sources and baselines first, then whole and policy on the
#   three tasks, then the rest (across-task and curricula), so a sitting that ends early leaves the primary
#   question answered first.
name: small_ln
description: the small study with layer-normalised critics in every run, 5 seeds (10 for fine-tuning on tasks 1 and 3)
seeds: [0, 1, 2, 3, 4]
population: true           # one process per condition trains its 5 seeds (population=5); false: a run per seed
# Seeds 5-9 for the fine-tuning question left open on tasks 1 and 3, registered on 2026-12-24 (third sitting)
# before any of these runs, after seeds 0-4 of every run below had been seen: final minus zero-shot +0.089
# (p = 0.13) whole and +0.066 (p = 0.25) policy on random size, +0.117 (p = 0.067) and +0.097 (p = 0.14) on
# random mass; spread 0.105-0.119 per seed. The confirmatory test: all 10 seeds, one-sample t, two-sided, at
# Pocock's level for two looks (0.0294: the first look, which rejected nothing on these at 5 %, is then one of
# a two-look design whose error is 5 %); it detects a mean gain of about 0.12 80 % of the time at that spread,
# so the observed means sit at the edge of what it can find. Seeds 5-9 alone are reported as a replication.
# scratch gets the seeds too, so that the secondary claims (fine-tuning against scratch) compare 10 with 10.
more_seeds:
  seeds: [5, 6, 7, 8, 9]
  runs: [size/scratch, size/whole, size/policy, mass/scratch, mass/whole, mass/policy]
  alpha: 0.0294
  registered: >-
    seeds 5-9 of scratch, whole and policy on tasks 1 and 3 (and the fixed sources 5-9 they start from) were
    added on 2026-12-24 after seeds 0-4 had been seen, before any run of them; the test of all ten seeds is
    at Pocock's two-look level 0.0294 (conf/study/small_ln.yaml says why).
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
  - agent.critic_layer_norm=true      # this study's departure from small (above)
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
    overrides: [+experiment=small/finetune, transfer=whole, transfer.anchor_fade_steps=90000]
    source: fixed
  policy:                  # policy-only fine-tuning (Figs 5-7)
    overrides: [+experiment=small/finetune, transfer=policy]
    source: fixed
  across_whole:            # across-task fine-tuning from grasping (Fig 8)
    overrides: [+experiment=small/finetune, transfer=whole, transfer.anchor_fade_steps=90000]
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
  name: study_small_ln     # docs/study_small_ln.md, docs/images/study_small_ln_*.png
  baseline: scratch
  window: 20               # episodes in the rolling mean (time to threshold, recovery after a switch)
  # The claims' endpoints, fixed before the runs (trifinger_mj/study/claims.py names each claim's):
  late_from: 0.7           # late: the training curve's mean over the last 30 % of the budget, after every switch
  ttt_of_baseline: 0.8     # time to threshold: to 0.8 x the baseline's mean late level, from the first target-task step
  early_fraction: 0.3      # early evaluations: the evaluations during training in the first 30 % of the budget
  drop_span: 5000          # drop at a switch: the curve's mean over 5 k env steps before it minus the 5 k after
  relative_margin: 0.2     # "no gain", "matches", "not worse", "no drop": within 20 % of the reference's mean
  compare_with: small      # each condition beside the small study's (results/small)
  registered: >-
    the endpoints, verdict rules and margins are the small study's (fixed at commit b707795 on 2026-12-18,
    amended on 2026-12-20; docs/study.md). This study's two departures (layer-normalised critics in every
    run, whole-model's anchor fading out) and its primary endpoint for fine-tuning (each fine-tuned seed's
    final evaluation minus its own zero-shot level, one-sample t) were registered at the commit that added
    conf/study/small_ln.yaml (2026-12-24), before any of its runs, after every run of the small study had
    been seen.
rate:                      # assumed until runs of this study have measured it
  steps_per_s: 215          # a one-thread single run beside another job (3 x 100/s in a population, / 1.4)
  eval_steps_per_s: 1000
  population_speedup: 1.4
  startup_s: 10
