# Frozen uncertainty thresholds for adaptive rollout truncation, written by `mopo calibrate`.
# thresholds[anchor@k]: median over the full-horizon warm-up iterations of the batch-mean epistemic
# uncertainty at forecast step k, averaged over the runs listed.
# source: the task, state layout (name: [start, stop]) and dataset they were calibrated on; train-wm
# refuses them for another task or layout. dataset_id: sha256 of the dataset's meta, lengths and end rows.
# kind: its collection config (less where and how it ran), transitions and per-dim state mean and std;
# train-wm warns when its dataset is another kind of data (worldmodel/data/kind.py).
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
    kind:
      collection:
        task: anymal
        num_envs: 256
        iterations: 800
        num_steps_per_env: 24
        max_segment_length: 200
        init_at_random_ep_len: false
        ppo:
          num_learning_epochs: 5
          num_mini_batches: 4
          clip_param: 0.2
          gamma: 0.99
          lam: 0.95
          value_loss_coef: 1.0
          entropy_coef: 0.005
          learning_rate: 0.001
          max_grad_norm: 1.0
          learning_rate_schedule: adaptive
          desired_kl: 0.01
          use_clipped_value_loss: true
        actor:
          hidden_dims: [128, 128, 128]
          activation: elu
          obs_normalization: true
          init_std: 0.5
          std_type: scalar
        critic:
          hidden_dims: [128, 128, 128]
          activation: elu
          obs_normalization: true
      transitions: 4915200
      state_mean: [-0.125, -0.03919, -0.003342, -0.01261, 0.003426, -0.06513, -0.007154,
        0.01617, -0.9946, -0.04062, 0.08983, 0.141, 0.01602, 0.07847, 0.08413, 0.04709,
        0.08323, -0.1001, 0.04595, -0.04246, -0.09738, -0.009824, -0.008774, -0.06123,
        0.01818, -0.01152, -0.1751, -0.002698, 0.03007, 0.0968, 0.01422, 0.0151, 0.1539,
        -5.947, -12.85, 13.76, 1.362, -11.5, 6.616, -2.073, 4.49, -8.568, 5.474, 12.14,
        -12.92]
      state_std: [0.3005, 0.3002, 0.1417, 1.027, 0.5226, 0.4626, 0.05435, 0.07287,
        0.04676, 0.1405, 0.2724, 0.2975, 0.1803, 0.2358, 0.2102, 0.1549, 0.1742, 0.2759,
        0.1355, 0.2531, 0.2061, 1.993, 2.101, 3.856, 2.048, 2.506, 3.899, 2.011, 2.29,
        4.281, 1.975, 2.299, 3.94, 28.53, 37.67, 26.03, 28.1, 36.68, 22.39, 28.67,
        35.01, 22.43, 29.71, 37.97, 24.78]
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
