# Size tier for 2 CPU cores, stacked last (`--config configs/ant/wm.yaml --config configs/wm/fixed32.yaml
# --config configs/ant/wm_quick.yaml`): the quick dataset of collect.yaml, a 2x128 GRU, 75 iterations with a
# proportionally shorter warm-up (25 + 5). configs/README.md has the measurements behind optim, loss and threads.
data:
  path: runs/collect/ant_quick/dataset
  device_cache: false
model:
  hidden_size: 128
  head_hidden: [128, 128]
truncation:
  iterations: 75
  warmup_single_iterations: 25
  warmup_full_iterations: 5
  threshold_file: configs/ant/thresholds_quick.yaml   # calibrated on the quick data: calibrate_quick.yaml
optim:
  lr: 1.0e-3   # 3e-3 diverged once the 32-step warm-up began
  batch_size: 64
  minibatches_per_iteration: 16   # 1,200 Adam steps in 75 iterations
loss:
  state: mse   # the Gaussian NLL left the means at persistence on this data
log:
  val_windows: 512
  checkpoint_interval: 5
device: cpu
torch_threads: 1   # 2 intra-op threads on 2 shared cores made these small matmuls ~15x slower
