# MOPO-PPO in an ANYmal-D world model at paper scale (GPU): 4096 imagined envs, 160-step imagined episodes,
# reward r - lambda * u / u_ref with the ensemble's epistemic disagreement u (lambda and u_ref: configs/README.md).
# Velocity commands are not in the dataset: the imagination draws them per env and resamples them every 10 s
# (the task context, envs/tasks/anymal.py); contacts for the reward come from the model's contact head.
# Termination `either`: the learned termination head (base contact, which no state-only rule sees) OR the
# task's state rule (tilt beyond 1.2 rad).
# `mopo train-policy --config configs/anymal/mopo.yaml world_model=runs/wm/anymal_adaptive lambda=1.0`
world_model: runs/wm/anymal_adaptive
imagination:
  num_envs: 4096
  episode_length: 160
  penalty_lambda: 1.0
  penalty: reward_scaled   # lambda * r_scale * u / u_ref: lambda = 1 costs one std of the data's step reward at u_ref (RESULTS.md, claim 14)
  uncertainty: disagreement
  prediction: random_head
  termination: either
iterations: 1000
num_steps_per_env: 24
ppo:
  learning_rate: 1.0e-3
  entropy_coef: 0.005
actor:
  hidden_dims: [128, 128, 128]
  init_std: 0.5
critic:
  hidden_dims: [128, 128, 128]
sim_eval_interval: 50
sim_eval_starts: 64
sim_eval_horizon: 160
run_dir: runs/mopo/anymal
device: auto
