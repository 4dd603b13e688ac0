# Adaptive rollout truncation with a conformal threshold (issue 23; paper, Robustness): stop each rollout at the first
# forecast step past h_min whose batch-mean u reaches T, T = the ceil((n+1)(1-alpha))-th smallest u at step `anchor` of
# n held-out warm-up rollouts: 1 - alpha of held-out rollouts stayed under it there (worldmodel/conformal.py).
# T comes from the robot's threshold_file, written by `mopo calibrate --config <robot>/calibrate_quick.yaml alpha=0.1`
# (the same alpha as here; calibrate prints its coverage on held-out validation windows).
truncation:
  mode: adaptive
  threshold: conformal
  alpha: 0.1
  anchor: 2
