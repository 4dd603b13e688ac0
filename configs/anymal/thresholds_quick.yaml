# Frozen uncertainty thresholds for adaptive rollout truncation, written by `mopo calibrate`.
# thresholds[anchor@k]: median over the full-horizon warm-up iterations of the batch-mean epistemic
# uncertainty at forecast step k, averaged over the runs listed.
ensemble:
  thresholds:
    anchor@2: 0.014169525646138936
    anchor@4: 0.01295894202000151
    anchor@6: 0.012245838433348885
    anchor@8: 0.01190164665846775
  per_run:
  - anchor@2: 0.014534685935359448
    anchor@4: 0.013033267401624471
    anchor@6: 0.01207367586903274
    anchor@8: 0.011915223964024335
  - anchor@2: 0.013286760600749403
    anchor@4: 0.012283510935958475
    anchor@6: 0.01168960944050923
    anchor@8: 0.01125239598331973
  - anchor@2: 0.014687130402307957
    anchor@4: 0.013560047722421587
    anchor@6: 0.012974229990504682
    anchor@8: 0.012537320028059185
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
