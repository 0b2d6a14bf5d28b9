# What a 2-core CPU trains in minutes to hours (trifinger_mj.agent.PRESETS["cpu_fast"]; docs/agent.md).
name: cpu_fast
gamma: 0.99
tau: 0.005
lr: 0.001
lr_final: 0.0001    # lr falls linearly to it over the run (null: constant)
batch_size: 128
buffer_size: 1000000
hidden_sizes: [128, 128]
learning_starts: 1000
updates_per_step: 0.5
alpha: 1.0
learn_alpha: true
target_entropy: null
timeout_as_terminal: false
device: auto
cuda_graph: false
# Options for more learning per second (docs/agent.md#options-for-more-learning-per-second); 3-step returns
# since 2026-12-18: the goal and mass tasks learned 2-3x faster in the same wall time; layer-normalised
# critics since 2026-12-24: random goal +0.17 in 10 minutes, 3 seeds, p = 0.029 (docs/learning.md)
n_step: 3                    # rewards summed over n env steps before bootstrapping
critic_layer_norm: true      # LayerNorm between each critic layer's matmul and its ReLU (RLPD)
crossq: false                # CrossQ: batch-renormalised critic, no target network (needs tau: 1.0)
policy_delay: 1              # critic updates per actor and temperature update (CrossQ: 3)
adam_beta1: 0.9              # Adam's first-moment decay (CrossQ: 0.5)
