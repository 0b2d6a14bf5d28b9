# The actor only from transfer.source, with its temperature and its run's replay buffer (50/50 beside the
# new data); the critic starts fresh and first learns the loaded policy's values in 20 k critic-only updates;
# once the actor moves, a KL term to the loaded actor holds it near (weight 1 x mean|Q|, falling to 0.1 over
# 10 k env steps and held there). Without that anchor the actor collapses as soon as it follows the fresh
# critic, however long the critic was fitted (docs/transfer.md). policy_paper is the paper's pipeline (the
# actor only; critic and temperature fresh).
defaults:
  - none
  - _self_
name: policy
mode: policy
replay: true
temperature: source
critic_pretrain: 20000
actor_anchor: 1.0
anchor_steps: 10000
anchor_final: 0.1
zero_shot_episodes: 100     # the loaded agent before any update: the jump start
