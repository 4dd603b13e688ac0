# Frozen uncertainty thresholds for adaptive rollout truncation, written by `mopo calibrate`.
# thresholds[anchor@k]: median over the full-horizon warm-up iterations of the batch-mean epistemic
# uncertainty at forecast step k, averaged over the runs listed.
ensemble:
  thresholds:
    anchor@2: 0.02079822460655123
    anchor@4: 0.03305399565336605
    anchor@6: 0.040582097290704645
    anchor@8: 0.046406464418396354
  per_run:
  - anchor@2: 0.021101093385368586
    anchor@4: 0.033566218451596797
    anchor@6: 0.04144328460097313
    anchor@8: 0.047578210942447186
  - anchor@2: 0.020070778904482722
    anchor@4: 0.031637422856874764
    anchor@6: 0.03907024092040956
    anchor@8: 0.044925099704414606
  - anchor@2: 0.021222801529802382
    anchor@4: 0.03395834565162659
    anchor@6: 0.041232766350731254
    anchor@8: 0.04671608260832727
  runs:
  - runs/calibrate/anymal_quick/seed_0
  - runs/calibrate/anymal_quick/seed_1
  - runs/calibrate/anymal_quick/seed_2
  dataset: runs/collect/anymal_quick/dataset
  warmup:
  - 25
  - 5
  calibrate_config:
    train_config: configs/anymal/wm_fixed32_quick.yaml
    train_overrides: []
    seeds: 3
    anchors:
    - 2
    - 4
    - 6
    - 8
    output: configs/anymal/thresholds_quick.yaml
    run_dir: runs/calibrate/anymal_quick
  versions:
    python: 3.11.7
    mopo-wm: 0.1.0
    torch: 2.13.0+cpu
    rsl-rl-lib: 5.5.1
    gymnasium: 1.4.0
    mujoco: 4.0.1
    numpy: 2.4.6
    tensordict: 0.15.3
