# Fixed-32 baseline and the comparisons' reference: after the warm-up, every rollout takes all 32 steps.
truncation:
  mode: fixed
  fixed_horizon: 32
