# MOPO-PPO on the medium ANYmal-D world model, 2 CPU cores: 256 imagined envs, 40 PPO iterations (a third more than
# the quick tier; the 15 sweep cells then take about 25 minutes), a simulator evaluation every 10.
base: mopo.yaml
world_model: runs/wm/anymal_adaptive_medium
imagination:
  num_envs: 256
iterations: 40
sim_eval_interval: 10
sim_eval_starts: 16
actor:
  hidden_dims: [128, 128]
critic:
  hidden_dims: [128, 128]
run_dir: runs/mopo/anymal_medium
device: cpu
torch_threads: 1
