# python -m trifinger_mj.train [task=...] [curriculum=...] [transfer=...] [agent=...] [+experiment=...]
defaults:
  - eval: default             # before task: each task sets its eval.initial_joint_noise (conf/task/)
  - task: fixed_quick         # the fixed push, set up to learn in minutes (conf/task/fixed_quick.yaml)
  - curriculum: none
  - transfer: none
  - agent: cpu_fast
  - override hydra/help: train   # python -m trifinger_mj.train --help (conf/hydra/help/train.yaml)
  - override hydra/job_logging: none   # the run writes its console lines to train.log itself
  - _self_

demos:                      # scripted episodes sampled beside the learner's own (grasp task, fixed push only)
  episodes: 0               # 0: none (trifinger_mj/demonstrations.py; docs/training.md)
  fraction: 0.5             # share of every batch from them; null: uniform over both buffers
  joint_noise: 0.02         # rad, each demonstration's start-pose noise
  clone_weight: 0.0         # behaviour cloning of them in the actor's loss (x mean|Q|, as TD3+BC); 0: none
seed: 0
total_steps: 200000         # env steps on the target task (pre-training runs are separate runs)
checkpoint_every: 20000     # env steps; a killed run loses at most this much
log_every: 1000             # env steps between console lines and TensorBoard losses
save_replay: true           # checkpoint the replay buffer too, so a resumed or extended run goes on exactly
                            # (4 x (2 x 56 + 9 + 2) = 492 bytes a transition: 98 MB at 200 k; docs/agent.md)
stop_at: null               # e.g. 0.9: end once an evaluation, confirmed on stop_episodes held-out episodes, reaches it
stop_episodes: 100
stop_metric: fractional_success_mean   # or success_mean; grasp_success_mean on the grasp task
torch_threads: 1            # per job; one is best on 2 cores with an env stepping beside it
quiet: false
population: 1               # K > 1: seeds seed..seed+K-1 in one process, one batched update, one folder each
out_dir: runs               # relative paths are relative to where the command runs

hydra:
  callbacks:
    # Checks the config (and a transfer source) before Hydra makes a run folder: trifinger_mj/preflight.py.
    check_config:
      _target_: trifinger_mj.preflight.CheckBeforeRun
  run:
    # No timestamp: rerunning the same command finds the same directory and resumes.
    dir: ${out_dir}/${dirname:${hydra:job.override_dirname},${transfer.source}}/seed=${seed}
  sweep:
    # The same folders as single runs: rerunning a sweep resumes its runs.
    dir: ${out_dir}
    subdir: ${dirname:${hydra:job.override_dirname},${transfer.source}}/seed=${seed}
  job:
    chdir: false
    config:
      override_dirname:
        # Seeds get their own level; paths and run-time settings stay out of condition names (a transfer
        # source is named by a short tag instead: run_dirname in trifinger_mj/train.py).
        # total_steps too: a larger one extends the run in its folder.
        exclude_keys: [seed, transfer.source, out_dir, torch_threads, quiet, log_every, checkpoint_every,
                       save_replay, agent.device, hydra.launcher.n_jobs, total_steps, population, stop_at,
                       stop_episodes, stop_metric, transfer.zero_shot_episodes]
