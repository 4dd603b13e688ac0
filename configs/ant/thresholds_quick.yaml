# Frozen uncertainty thresholds for adaptive rollout truncation, written by `mopo calibrate`.
# thresholds[anchor@k]: median over the full-horizon warm-up iterations of the batch-mean epistemic
# uncertainty at forecast step k, averaged over the runs listed.
ensemble:
  thresholds:
    anchor@2: 0.023710919350075226
    anchor@4: 0.01713475932289536
    anchor@6: 0.012778183037880808
    anchor@8: 0.010246941722774258
  per_run:
  - anchor@2: 0.02260530984494835
    anchor@4: 0.01708719792077318
    anchor@6: 0.012810157903004438
    anchor@8: 0.010182893427554518
  - anchor@2: 0.023731504566967487
    anchor@4: 0.01805606106063351
    anchor@6: 0.013618164462968707
    anchor@8: 0.010805363825056702
  - anchor@2: 0.024795943638309836
    anchor@4: 0.016261018987279385
    anchor@6: 0.01190622674766928
    anchor@8: 0.009752567915711552
  runs:
  - runs/calibrate/ant_quick/seed_0
  - runs/calibrate/ant_quick/seed_1
  - runs/calibrate/ant_quick/seed_2
  dataset: runs/collect/ant_quick/dataset
  warmup:
  - 25
  - 5
  calibrate_config:
    train_config: configs/ant/wm_fixed32_quick.yaml
    train_overrides: []
    seeds: 3
    anchors:
    - 2
    - 4
    - 6
    - 8
    output: configs/ant/thresholds_quick.yaml
    run_dir: runs/calibrate/ant_quick
  versions:
    python: 3.11.7
    mopo-wm: 0.1.0
    torch: 2.13.0+cpu
    rsl-rl-lib: 5.5.1
    gymnasium: 1.4.0
    mujoco: 4.0.1
    numpy: 2.4.6
    tensordict: 0.15.3
