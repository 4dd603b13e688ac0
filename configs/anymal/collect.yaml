# Quick ANYmal-D collection: PPO in the MuJoCo ANYmal-D task, every transition logged, with the 8 contact flags
# and the base-contact termination (envs/collection/collect.py, envs/tasks/anymal.py).
# 66 iterations x 64 envs x 24 steps = 101,376 transitions in segments of at most 200 rows.
# PPO as Isaac Lab's flat ANYmal-D agent (rsl-rl): 24 steps per env, 5 epochs, 4 mini-batches, lr 1e-3,
# entropy 0.005, actor/critic 128-128-128. Enough to exercise the pipeline, not a paper dataset.
task: anymal
num_envs: 64
sim_threads: 2
iterations: 66
num_steps_per_env: 24
seed: 0
device: cpu
max_segment_length: 200
out_dir: runs/collect/anymal_quick
ppo:
  learning_rate: 1.0e-3
  entropy_coef: 0.005
critic:
  hidden_dims: [128, 128, 128]
actor:
  hidden_dims: [128, 128, 128]
  init_std: 0.5   # not 1.0: the random robot falls within tens of steps (configs/README.md)
