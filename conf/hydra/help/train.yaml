# python -m trifinger_mj.train --help (conf/config.yaml picks it: override hydra/help: train).
# Hydra fills in $APP_CONFIG_GROUPS; ${...} shows the composed value, so `--help task=size` shows size's.
app_name: trifinger_mj.train
header: |
  python -m trifinger_mj.train [GROUP=OPTION ...] [KEY=VALUE ...] [+experiment=PRESET] [-m]

  Trains a SAC agent on CausalWorld's TriFinger pushing tasks (MuJoCo), from scratch, with a curriculum
  or fine-tuned from an earlier run; evaluates the deterministic policy on fixed seeds as it goes; writes
  checkpoints, episodes.csv, summary.json, train.log and TensorBoard logs to ${out_dir}/<overrides>/seed=<seed>.
  Rerunning the same command resumes that run; a finished run is not trained again, unless total_steps grew.
footer: |
  Docs: docs/training.md (tasks, curricula, transfer, the paper's experiments, run folders, sweeps),
  docs/agent.md (SAC settings), docs/evaluation.md (python -m trifinger_mj.evaluate RUN_DIR).
  Hydra's own flags and config groups: --hydra-help.
template: |
  ${hydra.help.header}
  == Examples ==
    python -m trifinger_mj.train                          the defaults: the fixed push, 9-14 minutes
    python -m trifinger_mj.train +experiment=quickstart   the same set-up for 800 k steps, about an hour
    python -m trifinger_mj.train +experiment=small/baseline task=size      task 1 from scratch, CPU scale
    python -m trifinger_mj.train +experiment=small/pretrain_fixed          pre-training for fine-tuning
    python -m trifinger_mj.train +experiment=small/finetune task=goal transfer=whole \
        'transfer.source="runs/+experiment=small_pretrain_fixed/seed=0"'  fine-tuning from that run
    python -m trifinger_mj.train +experiment=paper/baseline task=mass      the paper's scale
    python -m trifinger_mj.train population=3             seeds 0, 1, 2 side by side in one process
    python -m trifinger_mj.train -m seed=0,1,2 task=size  a sweep: one job per seed
    python -m trifinger_mj.train --cfg job task=goal      print the composed config, train nothing
    tensorboard --logdir runs

  == Config groups (GROUP=OPTION; presets: +experiment=OPTION) ==
  $APP_CONFIG_GROUPS

  == Main settings (KEY=VALUE; now: the composed values) ==
    total_steps=N            env steps of training (now ${total_steps})
    seed=S                   the run's seed (now ${seed}); evaluation seeds are eval.seed, eval.seed+1, ...
    population=K             K seeds in one process: seeds seed .. seed+K-1
    eval.every=N             env steps between evaluations, 0: at the end only (now ${eval.every})
    eval.episodes=N          evaluation episodes (now ${eval.episodes})
    eval.initial_joint_noise=RAD   evaluation start-pose noise, set per task (now ${eval.initial_joint_noise})
    task.env.KEY=VALUE       the env's arguments, e.g. task.env.episode_seconds=5.0, task.env.skip_frame=3
    agent.KEY=VALUE          SAC settings, e.g. agent.lr=1e-4, agent.device=cuda
    demos.episodes=N         scripted episodes sampled beside the run's own (grasp, fixed push; now ${demos.episodes})
    out_dir=DIR              where run folders go (now ${out_dir})
  All keys and their values: --cfg job (with your overrides).

  ${hydra.help.footer}
