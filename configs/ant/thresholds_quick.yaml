# Frozen uncertainty thresholds for adaptive rollout truncation, written by `mopo calibrate`.
# thresholds[anchor@k]: median over the full-horizon warm-up iterations of the batch-mean epistemic
# uncertainty at forecast step k, averaged over the runs listed.
ensemble:
  thresholds:
    anchor@2: 0.03145112399943173
    anchor@4: 0.03417709745311489
    anchor@6: 0.03233657870441675
    anchor@8: 0.031257291324436665
  per_run:
  - anchor@2: 0.029473095200955868
    anchor@4: 0.03255737433210015
    anchor@6: 0.03130363847594708
    anchor@8: 0.03045989281963557
  - anchor@2: 0.029220758704468608
    anchor@4: 0.032354591065086424
    anchor@6: 0.03052687318995595
    anchor@8: 0.02947879966814071
  - anchor@2: 0.03565951809287071
    anchor@4: 0.037619326962158084
    anchor@6: 0.035179224447347224
    anchor@8: 0.033833181485533714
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
