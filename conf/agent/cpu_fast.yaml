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
