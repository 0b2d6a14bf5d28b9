# The deterministic policy on fixed evaluation seeds (seed, seed+1, ...), the same for every method.
every: 10000                 # env steps between evaluations; 0: only at the end
episodes: 10
seed: 10000
initial_joint_noise: ${task.eval_joint_noise}   # rad; set per task (the fixed task needs some)
