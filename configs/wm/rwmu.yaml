# RWM-U baseline: 32 steps from iteration 0, no warm-up, no bootstrap.
truncation:
  mode: rwmu
