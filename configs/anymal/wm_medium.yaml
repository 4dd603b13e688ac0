# Medium size tier for 2 CPU cores, stacked last (`--config configs/anymal/wm.yaml --config configs/wm/adaptive.yaml
# --config configs/anymal/wm_medium.yaml`): the medium ANYmal-D dataset of collect_medium.yaml and a world model a
# size up from the quick tier: the paper's 2x256 GRU and 256-256 heads, 100 iterations with the paper's warm-up
# proportions (50 + 10 of 150 become 33 + 7 of 100). Wall times are in BENCHMARKS.md.
data:
  path: runs/collect/anymal_medium/dataset
  device_cache: false
truncation:
  iterations: 100
  warmup_single_iterations: 33
  warmup_full_iterations: 7
  threshold_file: configs/anymal/thresholds_medium.yaml   # calibrated on the medium data: calibrate_medium.yaml
optim:
  lr: 1.0e-3
  batch_size: 64
  minibatches_per_iteration: 16
loss:
  state: mse
log:
  val_windows: 1024
  checkpoint_interval: 5
device: cpu
torch_threads: 1
