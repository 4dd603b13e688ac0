# Frozen uncertainty thresholds for adaptive rollout truncation, written by `mopo calibrate`.
# thresholds[anchor@k]: median over the full-horizon warm-up iterations of the batch-mean epistemic
# uncertainty at forecast step k, averaged over the runs listed.
ensemble:
  thresholds:
    anchor@2: 0.004061298988138636
    anchor@4: 0.004269736838371803
    anchor@6: 0.004530678658435742
    anchor@8: 0.004901463359904786
  per_run:
  - anchor@2: 0.004228353849612176
    anchor@4: 0.004556194529868662
    anchor@6: 0.005163918831385672
    anchor@8: 0.005487415241077542
  - anchor@2: 0.004364862572401762
    anchor@4: 0.004454233683645725
    anchor@6: 0.004654736956581473
    anchor@8: 0.005013075657188892
  - anchor@2: 0.0035906805424019694
    anchor@4: 0.0037987823016010225
    anchor@6: 0.0037733801873400807
    anchor@8: 0.004203899181447923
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
