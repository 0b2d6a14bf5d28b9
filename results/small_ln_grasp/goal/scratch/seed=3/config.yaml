run:
  key: goal/scratch/seed=3
  command: python -m trifinger_mj.train task.env.max_target_step=0.03 agent.lr=0.001
    agent.lr_final=0.0001 eval.every=10000 eval.episodes=10 torch_threads=1 save_replay=True
    transfer.zero_shot_episodes=100 agent.critic_layer_norm=True task=goal transfer.actor_anchor=0
    +experiment=small/baseline total_steps=150000 population=5 seed=0 out_dir=runs/study/small_ln_grasp
  overrides: null
config:
  eval:
    every: 10000
    episodes: 10
    seed: 10000
    initial_joint_noise: 0.0
  task:
    name: goal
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
      intermediate: goal_intermediate
      advanced: goal_advanced
    ood: goal_ood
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
    optimizer: false
    temperature: null
    critic_warmup: 0
    critic_pretrain: 0
    replay: false
    replay_fraction: 0.5
    zero_shot_episodes: 100
    actor_anchor: 0
    anchor_steps: 0
    anchor_final: 0.0
    anchor_fade_steps: 0
    anchor_holds_temperature: false
    fresh_critic_layer_norm: false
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
    n_step: 3
    critic_layer_norm: true
    crossq: false
    policy_delay: 1
    adam_beta1: 0.9
  seed: 3
  total_steps: 150000
  checkpoint_every: 25000
  log_every: 1000
  save_replay: true
  stop_at: null
  stop_episodes: 100
  stop_metric: fractional_success_mean
  torch_threads: 1
  quiet: false
  population: 5
  out_dir: runs/study/small_ln
