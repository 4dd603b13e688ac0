# MOPO-PPO sized for 2 CPU cores: 256 imagined envs, 30 PPO iterations, a simulator evaluation every 10.
base: mopo.yaml
world_model: runs/wm/anymal_adaptive_quick
imagination:
  num_envs: 256
iterations: 30
sim_eval_interval: 10
sim_eval_starts: 16
actor:
  hidden_dims: [128, 128]
critic:
  hidden_dims: [128, 128]
run_dir: runs/mopo/anymal_quick
device: cpu
torch_threads: 1
