# The paper's study at its own scale: python -m trifinger_mj.study paper   (a cluster's job, not a laptop's)
# CausalWorld's SAC baseline as the paper ran it (agent=causalworld, skip_frame 3, 833-step episodes, the
# joint targets unlimited, a constant learning rate: conf/experiment/paper/*), 10 seeds as its figures.
# No study-wide change of the action interface or the schedule: the paper's own set-up throughout.
#
# Budgets (env steps; the paper gives none, docs/training.md "The paper's experiments"):
#   pre-training  fixed push  10 x 1 M   =  10 M;  grasp 10 x 100 k = 1 M (a tenth)
#   target tasks  20 conditions x 10 seeds = 200 runs x 3 M = 600 M
#   training      611 M env steps; at about 40 env steps/s per one-thread CPU job (41 updates/s of the
#                 causalworld networks, one update per env step: docs/benchmarks.md) that is 4,240 core-hours:
#                 on 64 SLURM jobs side by side (`jobs`; sweeps go to the queue side by side) 7 hours of
#                 pre-training, then 65 of target runs, about 80 hours with evaluation (--dry-run's estimate);
#                 a GPU per job (agent.device=cuda, agent.cuda_graph=true) for much less
#   evaluation    210 runs x up to 2 splits x 100 episodes x 833 steps = 40 M steps, about 3 hours on 64 jobs
#                 run locally by the study process (evaluate is not a Hydra app): give it a node, or lower
#                 `jobs` there
name: paper
description: the paper's scale and set-up, 10 seeds, for a SLURM cluster
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
population: false
source_seed: same
launcher: slurm
launcher_overrides: []     # e.g. [hydra.launcher.partition=cpu, hydra.launcher.timeout_min=4320]
launch: sweeps             # one array job per sweep; the study waits for each
jobs: 64
overrides:
  - eval.every=100000      # 10 episodes every 100 k: the presets' 100 episodes would cost 83 k steps each
  - eval.episodes=10
  - save_replay=true       # a preempted job resumes exactly, its replay buffer included
  - transfer.zero_shot_episodes=100   # every run's jump start: its agent on the target task before any update
pretrain:
  fixed:                   # until it succeeds: 0.9 on an evaluation and on 100 held-out confirmation episodes
    overrides: [+experiment=paper/pretrain_fixed, stop_at=0.9]
    total_steps: 1000000     # the cap
  grasp:                   # shown 100 scripted still grasps, sampled beside its own data and cloned: without
    # them SAC does not grasp (small scale: grasp success 0.02 at 100 k, 0.004 at 300 k; with them 0.70 at
    # 100 k, docs/transfer.md); a tenth of the push's budget, as the paper has it
    overrides: [+experiment=paper/pretrain_grasp, demos.episodes=100, demos.clone_weight=1.0]
    total_steps: 100000
tasks:
  size:                    # the paper's text's range [0.035, 0.095] (Table 1 says [0.015, 0.095])
    overrides: [task.stages.advanced=size_advanced_text]
    total_steps: 3000000
  goal:
    # Fine-tuning here without the anchor that transfer=whole / policy bring: it keeps a source that is
    # competent on the target (zero-shot 0.33 on random size, 0.86 on random mass), but the fixed-push source
    # knows one goal (0.11 here) and the grasp source pushes nothing (0.01), and an anchor holds them there:
    # 0.09 and 0.03 after 20 k steps where the same runs without it reached 0.21 and 0.17 (docs/transfer.md).
    # Decided from those zero-shot levels, before this study's runs. Runs without a transfer ignore it.
    overrides: [transfer.actor_anchor=0]
    total_steps: 3000000
  mass:
    total_steps: 3000000
conditions:
  scratch:
    overrides: [+experiment=paper/baseline]
  whole:
    overrides: [+experiment=paper/finetune, transfer=whole]
    source: fixed
  policy:
    overrides: [+experiment=paper/finetune, transfer=policy]
    source: fixed
  across_whole:
    overrides: [+experiment=paper/finetune, transfer=whole]
    source: grasp
    tasks: [goal]
  across_policy:
    overrides: [+experiment=paper/finetune, transfer=policy]
    source: grasp
    tasks: [goal]
  # the paper's switch points, read as thousands of env steps; each condition on the tasks its claims need
  two_stage_400:
    overrides: [+experiment=paper/curriculum]
    switch_at: [400000]
    tasks: [mass]
  two_stage_early:
    overrides: [+experiment=paper/curriculum]
    switch_at: [800000]
    tasks: [size, mass]
  two_stage_middle:
    overrides: [+experiment=paper/curriculum]
    switch_at: [1200000]
    tasks: [size, goal]
  two_stage_late:
    overrides: [+experiment=paper/curriculum]
    switch_at: [1800000]
    tasks: [size]
  three_stage:
    overrides: [+experiment=paper/curriculum, curriculum=three_stage]
    switch_at: [400000, 1200000]
evaluation:
  episodes: 100
  seed: 20000
results:
  bin_episodes: 4          # 3,600 episodes of a 3 M run -> 250 rows (max_rows raises the bin to 15)
  max_rows: 250
report:
  name: study_paper        # docs/study_paper.md
  baseline: scratch
  window: 20
  late_from: 0.7           # the endpoints as in small.yaml, the drop's span scaled with the budget
  ttt_of_baseline: 0.8
  early_fraction: 0.3
  drop_span: 100000
  relative_margin: 0.2
rate:
  steps_per_s: 40
  eval_steps_per_s: 1000
  population_speedup: 1.4
  startup_s: 60
