# Mixin for 2 CPU cores (use after a variant: `base: [wm_fixed32.yaml, wm_quick.yaml]`): the quick
# dataset of collect.yaml, a 2x128 GRU, 75 iterations with a proportionally shorter warm-up (25 + 5).
data:
  path: runs/collect/ant_quick/dataset
  device_cache: false
model:
  hidden_size: 128
  head_hidden: [128, 128]
schedule:
  iterations: 75
  warmup_single_iterations: 25
  warmup_full_iterations: 5
  threshold_file: configs/ant/thresholds_quick.yaml   # calibrated on the quick data: calibrate_quick.yaml
optim:
  lr: 1.0e-3   # 3e-3 diverged once the 32-step warm-up began (validation RMSE 1.3 -> 8.9 in 5 iterations)
  batch_size: 64
  minibatches_per_iteration: 16   # 1,200 Adam steps in 75 iterations; 4 x 256 (300 steps) barely left persistence
loss:
  # MSE rather than the Gaussian NLL here: on this Ant data the NLL left the means at persistence
  # (one-step validation RMSE 1.08 before and after 400 single-step updates, for min_log_std -10, -3 and
  # -1, with and without gradient clipping, and for beta-NLL 0.5), while MSE moved it to 0.95 in the same
  # updates. The NLL works on the synthetic tests; why it stalls on Ant is an open question (issue note).
  state: mse
log:
  val_windows: 512
  checkpoint_interval: 5
device: cpu
# One thread: on 2 cores with anything else running, torch's 2 intra-op threads made these small
# matmuls about 15x slower (measured: a 32-step iteration took 3.5 s with 1 thread, 45 s with 2).
torch_threads: 1
