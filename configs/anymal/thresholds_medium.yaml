# Frozen uncertainty thresholds for adaptive rollout truncation, written by `mopo calibrate`.
# thresholds[anchor@k]: median over the full-horizon warm-up iterations of the batch-mean epistemic
# uncertainty at forecast step k, averaged over the runs listed.
# source: the task, state layout (name: [start, stop]) and dataset they were calibrated on; train-wm
# refuses them for another task or layout. dataset_id: sha256 of the dataset's meta, lengths and end rows.
ensemble:
  thresholds:
    anchor@2: 0.01061779607941086
    anchor@4: 0.016270319814793766
    anchor@6: 0.01980284306531151
    anchor@8: 0.02249682213490208
  source:
    task: anymal
    state_dim: 45
    state_layout:
      base_lin_vel: [0, 3]
      base_ang_vel: [3, 6]
      projected_gravity: [6, 9]
      joint_pos: [9, 21]
      joint_vel: [21, 33]
      joint_torque: [33, 45]
    dataset: runs/collect/anymal_medium/dataset
    dataset_rows: 4944747
    dataset_id: ecbcc9a1eacaa624
  per_run:
  - anchor@2: 0.010282420495059341
    anchor@4: 0.01582351903198287
    anchor@6: 0.01935690507525578
    anchor@8: 0.021802982548251748
  - anchor@2: 0.01069398527033627
    anchor@4: 0.016706007125321776
    anchor@6: 0.02046112879179418
    anchor@8: 0.023458546143956482
  - anchor@2: 0.010876982472836971
    anchor@4: 0.016281433287076652
    anchor@6: 0.019590495328884572
    anchor@8: 0.02222893771249801
  runs:
  - runs/calibrate/anymal_medium/seed_0
  - runs/calibrate/anymal_medium/seed_1
  - runs/calibrate/anymal_medium/seed_2
  warmup: [33, 7]
  calibrate_config:
    train_config:
    - configs/anymal/wm.yaml
    - configs/wm/fixed32.yaml
    - configs/anymal/wm_medium.yaml
    train_overrides: []
    seeds: 3
    anchors: [2, 4, 6, 8]
    output: configs/anymal/thresholds_medium.yaml
    run_dir: runs/calibrate/anymal_medium
  versions:
    python: 3.11.7
    mopo-wm: 0.1.0
    torch: 2.13.0+cpu
    rsl-rl-lib: 5.5.1
    gymnasium: 1.4.0
    mujoco: 4.1.0
    numpy: 2.4.6
    tensordict: 0.15.7
