# python -m trifinger_mj.train [task=...] [curriculum=...] [transfer=...] [agent=...] [+experiment=...]
defaults:
  - task: fixed
  - curriculum: none
  - transfer: none
  - agent: cpu_fast
  - eval: default
  - _self_

seed: 0
total_steps: 20000          # env steps on the target task (pre-training runs are separate runs)
checkpoint_every: 10000     # env steps; a killed run loses at most this much
log_every: 1000             # env steps between console lines and TensorBoard losses
save_replay: false          # also checkpoint the replay buffer (large: see docs/agent.md)
torch_threads: 1            # per job; one is best on 2 cores with an env stepping beside it
quiet: false
out_dir: runs               # relative paths are relative to where the command runs

hydra:
  run:
    # No timestamp: rerunning the same command finds the same directory and resumes.
    dir: ${out_dir}/${dirname:${hydra:job.override_dirname},${transfer.source}}/seed=${seed}
  sweep:
    dir: ${out_dir}/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${dirname:${hydra:job.override_dirname},${transfer.source}}/seed=${seed}
  job:
    chdir: false
    config:
      override_dirname:
        # Seeds get their own level; paths and run-time settings stay out of condition names (a transfer
        # source is named by a short tag instead: run_dirname in trifinger_mj/train.py).
        exclude_keys: [seed, transfer.source, out_dir, torch_threads, quiet, log_every, checkpoint_every,
                       agent.device, hydra.launcher.n_jobs]
