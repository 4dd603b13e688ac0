# Quick Ant-v5 collection: PPO in MuJoCo, every transition logged (envs/collection/collect.py, CollectConfig).
# 100 iterations x 16 envs x 64 steps = 102,400 transitions; about 1.5 minutes on 2 CPU cores
# (measured: see benchmarks/collect_throughput.py). Enough to exercise the pipeline, not a paper dataset.
task: ant
num_envs: 16
iterations: 100
num_steps_per_env: 64
seed: 0
device: cpu
max_segment_length: 1000
out_dir: runs/collect/ant_quick
actor:
  init_std: 0.5   # not 1.0: the random robot falls within tens of steps (configs/README.md)
