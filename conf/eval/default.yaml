# The deterministic policy on fixed evaluation seeds (seed, seed+1, ...), the same for every method.
every: 10000                 # env steps between evaluations; 0: only at the end
episodes: 10
seed: 10000
initial_joint_noise: 0.0     # rad, uniform start-pose noise; each task sets its own (conf/task/: 0.02 on fixed)
