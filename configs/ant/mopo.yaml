# MOPO-PPO in an Ant world model at paper scale (GPU): 4096 imagined envs, 160-step imagined episodes,
# reward r - lambda * u / u_ref with the ensemble's epistemic disagreement u (lambda and u_ref: configs/README.md).
# `mopo train-policy --config configs/ant/mopo.yaml world_model=runs/wm/ant_adaptive lambda=1.0`
world_model: runs/wm/ant_adaptive
imagination:
  num_envs: 4096
  episode_length: 160
  penalty_lambda: 1.0
  penalty: reward_scaled   # lambda * r_scale * u / u_ref: lambda = 1 costs one std of the data's step reward at u_ref (RESULTS.md, claim 14)
  uncertainty: disagreement
  prediction: random_head
  termination: task
iterations: 1000
num_steps_per_env: 24
actor:
  init_std: 0.5
sim_eval_interval: 50
sim_eval_starts: 64
sim_eval_horizon: 160
run_dir: runs/mopo/ant
device: auto
