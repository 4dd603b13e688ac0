# Paper-scale ANYmal-D collection (the paper's ANYmal-D dataset: 31,250 segments of at most 200 rows, mean 192,
# about 6.0M transitions, D = 45, A = 12, 8 contact flags, termination): collect.yaml with
# 1000 iterations x 250 envs x 24 steps = 6,000,000 transitions (one per simulator step). Episodes are 1000 steps
# (20 s) and are cut into segments of at most 200 rows; terminations (base contact, mostly early in training)
# end segments sooner, so expect a little over 30,000 segments.
# PPO as Isaac Lab's flat ANYmal-D agent (rsl-rl) but with 250 CPU-simulated envs instead of 4096 GPU ones.
base: collect.yaml
num_envs: 250
iterations: 1000
device: auto
out_dir: runs/collect/anymal_paper
