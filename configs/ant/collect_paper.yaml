# Paper-scale Ant-v5 collection (the ANT dataset: ~6,000 trajectories of 1,000 steps = 6M transitions): collect.yaml
# with 1000 iterations x 50 envs x 120 steps = 6,000,000 transitions (one per simulator step).
# The budget is in simulator steps: episodes that terminate early (the Ant flips or leaves the healthy
# height range, mostly while the policy is still poor) end their segment there, so the dataset holds
# 6M transitions in MORE than 6,000 segments, many shorter than 1,000 rows; segments shorter than a
# 64-row window are dropped later by the windowing. Expect roughly an hour per million transitions per core.
base: collect.yaml
num_envs: 50
iterations: 1000
num_steps_per_env: 120
device: auto
out_dir: runs/collect/ant_paper
ppo:
  num_mini_batches: 4
