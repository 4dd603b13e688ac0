# World model on the ANYmal-D dataset at paper scale (GPU): 2x256 GRU, 5 heads, 150 iterations with the paper's
# warm-up (50 bootstrap single-step + 10 full-horizon). The dataset has the 8 contact flags and the termination
# flag, so the contact and termination heads are built automatically (from the dataset metadata).
# Stack a truncation variant (configs/wm/) after it, and wm_quick.yaml after that for 2 CPU cores
# (configs/README.md). Paths are relative to the repository root.
data:
  path: runs/collect/anymal_paper/dataset   # `mopo collect --config configs/anymal/collect_paper.yaml`
  device_cache: true           # keep the normalized dataset on the GPU (6M x 45 floats = 1.1 GB)
model:
  kind: ensemble
  backbone: shared
  hidden_size: 256
  num_layers: 2
  num_heads: 5
  head_hidden: [256, 256]
  feedback: per_head   # each head rolls out its own predictions, so disagreement grows with the step (README)
truncation:
  iterations: 150
  warmup_single_iterations: 50
  warmup_full_iterations: 10
  threshold_file: configs/anymal/thresholds.yaml   # written by `mopo calibrate --config configs/anymal/calibrate.yaml`
  anchor: 2
optim:
  lr: 1.0e-3
  batch_size: 1024
  minibatches_per_iteration: 20
log:
  val_windows: 4096
  checkpoint_interval: 10
device: auto
