# Size tier for 2 CPU cores, stacked last (`--config configs/anymal/wm.yaml --config configs/wm/fixed32.yaml
# --config configs/anymal/wm_quick.yaml`): the quick ANYmal-D dataset of collect.yaml, a 2x128 GRU, 75 iterations
# with a proportionally shorter warm-up (25 + 5). Optimizer, loss and threads as measured on Ant (configs/README.md).
data:
  path: runs/collect/anymal_quick/dataset
  device_cache: false
model:
  hidden_size: 128
  head_hidden: [128, 128]
truncation:
  iterations: 75
  warmup_single_iterations: 25
  warmup_full_iterations: 5
  threshold_file: configs/anymal/thresholds_quick.yaml   # calibrated on the quick data: calibrate_quick.yaml
optim:
  lr: 1.0e-3
  batch_size: 64
  minibatches_per_iteration: 16
loss:
  state: mse
log:
  val_windows: 512
  checkpoint_interval: 5
device: cpu
torch_threads: 1
