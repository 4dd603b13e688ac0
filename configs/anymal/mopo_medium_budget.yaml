# MOPO-PPO on the medium ANYmal-D world model with the behaviour policy's own budget and PPO: 256 imagined envs x
# 24 steps x 800 iterations = 4,915,200 imagined env-steps, the medium collection's 4,915,200 real ones
# (collect_medium.yaml: the same N, steps per env, iterations, learning rate, entropy, initial std and 128-128-128
# networks), so what differs from the behaviour's PPO is the dynamics. 16 to 23 minutes per cell on one free CPU thread
# (BENCHMARKS.md). RESULTS.md ("MOPO-PPO on medium ANYmal-D") has the 3-seed run at lambda = 1:
# `mopo sweep --config configs/anymal/sweep_medium.yaml --config configs/anymal/mopo_medium_budget.yaml 'lambdas=[1.0]'
# sweep_dir=runs/sweep/anymal_medium_budget`
base: mopo_medium.yaml
iterations: 800
sim_eval_interval: 50
actor:
  hidden_dims: [128, 128, 128]
critic:
  hidden_dims: [128, 128, 128]
run_dir: runs/mopo/anymal_medium_budget
