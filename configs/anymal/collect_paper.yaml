# Paper-scale ANYmal-D collection (the paper's ANYmal-D dataset: 31,250 segments of at most 200 rows, mean 192,
# about 6.0M transitions, D = 45, A = 12, 8 contact flags, termination).
# 1000 iterations x 250 envs x 24 steps = 6,000,000 transitions (one per simulator step). Episodes are 1000 steps
# (20 s) and are cut into segments of at most 200 rows; terminations (base contact, mostly early in training)
# end segments sooner, so expect a little over 30,000 segments.
# PPO as Isaac Lab's flat ANYmal-D agent (rsl-rl) but with 250 CPU-simulated envs instead of 4096 GPU ones.
task: anymal
num_envs: 250
sim_threads: 2
iterations: 1000
num_steps_per_env: 24
seed: 0
device: auto
max_segment_length: 200
out_dir: runs/collect/anymal_paper
ppo:
  learning_rate: 1.0e-3
  entropy_coef: 0.005
critic:
  hidden_dims: [128, 128, 128]
actor:
  hidden_dims: [128, 128, 128]
  # 0.5 rather than Isaac Lab's 1.0: with std 1 the stiff PD (kp 300, saturating at |a| > 0.53) makes the random
  # robot fall within ~30 steps (quick config measured: mean segment 30 rows, 689 windows of 64 rows; with 0.5:
  # mean segment 151 rows, 2,335 windows, same 101,376 transitions, 29 s on 2 cores).
  init_std: 0.5
