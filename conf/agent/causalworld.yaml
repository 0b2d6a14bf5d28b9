# CausalWorld's SAC baseline for pushing, which the paper followed (trifinger_mj.agent.PRESETS["causalworld"]).
name: causalworld
gamma: 0.95
tau: 0.001
lr: 0.0001
lr_final: null      # a number: lr falls linearly to it over the run
batch_size: 256
buffer_size: 1000000
hidden_sizes: [256, 256]
learning_starts: 1000
updates_per_step: 1.0
alpha: 0.001
learn_alpha: false
target_entropy: null
timeout_as_terminal: true    # CausalWorld treated time-outs as terminal states
device: auto                 # cpu, cuda, cuda:N or auto
cuda_graph: false            # capture the update in a CUDA graph (CUDA only)
# Options for more learning per second, all off (docs/agent.md#options-for-more-learning-per-second):
n_step: 1                    # rewards summed over n env steps before bootstrapping
critic_layer_norm: false     # LayerNorm between each critic layer's matmul and its ReLU (RLPD)
crossq: false                # CrossQ: batch-renormalised critic, no target network (needs tau: 1.0)
policy_delay: 1              # critic updates per actor and temperature update (CrossQ: 3)
adam_beta1: 0.9              # Adam's first-moment decay (CrossQ: 0.5)
