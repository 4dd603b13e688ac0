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
  batch_size: 256
  minibatches_per_iteration: 4
log:
  val_windows: 512
  checkpoint_interval: 5
device: cpu
# One thread: on 2 cores with anything else running, torch's 2 intra-op threads made these small
# matmuls about 15x slower (measured: a 32-step iteration took 3.5 s with 1 thread, 45 s with 2).
torch_threads: 1
