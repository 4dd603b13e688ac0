# Fixed-8 baseline: after the warm-up, every rollout takes 8 steps.
truncation:
  mode: fixed
  fixed_horizon: 8
