# Mixin for 2 CPU cores (use after a variant: `base: [wm_fixed32.yaml, wm_quick.yaml]`): the quick ANYmal-D
# dataset of collect.yaml, a 2x128 GRU, 75 iterations with a proportionally shorter warm-up (25 + 5).
# The optimizer and loss settings are the ones measured on Ant (configs/ant/wm_quick.yaml says why).
data:
  path: runs/collect/anymal_quick/dataset
  device_cache: false
model:
  hidden_size: 128
  head_hidden: [128, 128]
schedule:
  iterations: 75
  warmup_single_iterations: 25
  warmup_full_iterations: 5
  threshold_file: configs/anymal/thresholds_quick.yaml   # calibrated on the quick data: calibrate_quick.yaml
optim:
  lr: 1.0e-3
  batch_size: 64
  minibatches_per_iteration: 16
loss:
  state: mse   # Ant: the Gaussian NLL left the means at persistence on the quick data (configs/ant/wm_quick.yaml)
log:
  val_windows: 512
  checkpoint_interval: 5
device: cpu
torch_threads: 1   # on 2 shared cores, 2 intra-op threads made these small matmuls much slower (Ant, measured)
