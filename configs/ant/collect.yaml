# Quick Ant-v5 collection: PPO in MuJoCo, every transition logged (envs/collect.py, CollectConfig).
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
  # 0.5 rather than 1.0: with std 1 the random Ant jumps out of the healthy height range within ~60
  # steps, so most segments are shorter than one 64-row window (measured on the quick config: mean
  # segment 59 rows, 1,648 windows; with 0.5: mean 244 rows, 2,713 windows, return -61 -> +57).
  init_std: 0.5
