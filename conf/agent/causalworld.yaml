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
