# The actor only from transfer.source, with its temperature and its run's replay buffer (50/50 beside the
# new data); the critic starts fresh, layer-normalised (RLPD), and first learns the loaded policy's values in
# 20 k critic-only updates; once the actor moves, a KL term to the loaded actor holds it near (weight
# 1 x mean|Q|, falling to 0.1 over 10 k env steps, then to 0 over the next 90 k: it lets go). The
# temperature is learned throughout: under the anchor it falls toward 0 (the KL keeps the spread above the
# entropy target) and the policy ends near-deterministic; held instead (anchor_holds_temperature=true, the
# setting until 2026-12-22) the training episodes dip as the anchor lets go. Without the anchor the actor
# collapses as soon as it follows the fresh critic; without the layer norm it falls as the anchor lets go;
# with both it builds on its source (random size 0.35 zero-shot -> 0.54 over 60-150 k; its own task kept,
# 0.98 -> 0.96; docs/transfer.md). policy_paper is the paper's pipeline (the actor only; critic and
# temperature fresh).
defaults:
  - none
  - _self_
name: policy
mode: policy
replay: true
temperature: source
critic_pretrain: 20000
fresh_critic_layer_norm: true
actor_anchor: 1.0
anchor_steps: 10000
anchor_final: 0.1
anchor_fade_steps: 90000
anchor_holds_temperature: false
zero_shot_episodes: 100     # the loaded agent before any update: the jump start
