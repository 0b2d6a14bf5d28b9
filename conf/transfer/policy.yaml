# The actor only from transfer.source, with its temperature and its run's replay buffer (50/50 beside the
# new data); the critic starts fresh and first learns the loaded policy's values in 20 k critic-only updates
# before the actor moves: the least destructive policy-only setting measured, though it still dips
# (docs/transfer.md). policy_paper is the paper's pipeline (the actor only; critic and temperature fresh).
defaults:
  - none
  - _self_
name: policy
mode: policy
replay: true
temperature: source
critic_pretrain: 20000
zero_shot_episodes: 100     # the loaded agent before any update: the jump start
