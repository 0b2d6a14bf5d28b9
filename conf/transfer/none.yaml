name: none
mode: none
source: null
warmup_with_policy: true    # collect the first agent.learning_starts steps with the loaded policy
# What comes along with the loaded networks (trifinger_mj/transfer.py; docs/training.md#transfer). All
# false/0/null is the paper's SB3 pipeline: load the parts, learn on fresh data with fresh optimizers.
optimizer: false            # the loaded networks' Adam state too
temperature: null           # source | fresh; null: whole takes the source's, policy starts fresh
critic_warmup: 0            # env steps of critic-only updates (actor, temperature frozen) once updates start
critic_pretrain: 0          # critic-only gradient updates at once, before the first regular update
replay: false               # the source run's replay buffer (checkpoints/replay.pt), relabelled with this reward
replay_fraction: 0.5        # share of every batch from it (RLPD's symmetric sampling); null: uniform over both
zero_shot_episodes: 0       # evaluate the agent (loaded or fresh) on the target task before any update (0: no)
actor_anchor: 0.0           # weight of a KL to the loaded actor in the actor's loss (x mean |Q|; 0: none)
anchor_steps: 0             # env steps over which that weight falls linearly to anchor_final, from the actor's release
anchor_final: 0.0           # the weight from then on (0: the anchor lets go)
anchor_fade_steps: 0        # env steps after anchor_steps over which anchor_final falls on to 0 (0: held)
anchor_holds_temperature: false  # the temperature takes no step while the anchor holds the actor
fresh_critic_layer_norm: false   # policy-only: the fresh critic layer-normalised (sets agent.critic_layer_norm)
