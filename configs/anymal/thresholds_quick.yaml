# Frozen uncertainty thresholds for adaptive rollout truncation, written by `mopo calibrate`.
# thresholds[anchor@k]: median over the full-horizon warm-up iterations of the batch-mean epistemic
# uncertainty at forecast step k, averaged over the runs listed.
# source: the task, state layout (name: [start, stop]) and dataset they were calibrated on; train-wm
# refuses them for another task or layout. dataset_id: sha256 of the dataset's meta, lengths and end rows.
# kind: its collection config (less where and how it ran), transitions and per-dim state mean and std;
# train-wm warns when its dataset is another kind of data (worldmodel/dataset_kind.py).
ensemble:
  thresholds:
    anchor@2: 0.021173029749964673
    anchor@4: 0.03374255704693496
    anchor@6: 0.04188660873721043
    anchor@8: 0.04782301412584881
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
    dataset: runs/collect/anymal_quick/dataset
    dataset_rows: 101993
    dataset_id: c809c93b8636ca29
    kind:
      collection:
        task: anymal
        num_envs: 64
        iterations: 66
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
      transitions: 101376
      state_mean: [-0.008728, 0.02488, 0.02009, 0.03572, 0.002552, 0.05747, -0.00708,
        0.01392, -0.9692, 0.006399, 0.05835, -0.05282, 0.04054, 0.07337, -0.004945,
        0.01326, -0.074, 0.03889, -0.02499, -0.1021, 0.05452, -0.01142, -0.02415,
        -0.2149, 0.008713, -0.02738, -0.2196, -0.0235, 0.02316, 0.2016, 0.01387, 0.02194,
        0.2077, -0.952, -7.172, 13.38, 1.423, -10.6, 14.05, -3.338, 11.22, -14.11,
        2.838, 9.621, -11.35]
      state_std: [0.2994, 0.3317, 0.3272, 2.4, 1.017, 0.8856, 0.08664, 0.1912, 0.1275,
        0.182, 0.1965, 0.2052, 0.1745, 0.1948, 0.1969, 0.1874, 0.2, 0.2182, 0.171,
        0.1738, 0.2202, 4.394, 3.975, 6.861, 4.162, 3.602, 6.572, 4.141, 3.871, 6.811,
        4.383, 3.786, 6.932, 52.9, 54.99, 33.65, 52.28, 54.78, 33.99, 51.49, 55.49,
        34.63, 51.28, 55.61, 32.98]
  per_run:
  - anchor@2: 0.020661776536144316
    anchor@4: 0.033544650534167886
    anchor@6: 0.04236008343286812
    anchor@8: 0.04884310788474977
  - anchor@2: 0.02146317472215742
    anchor@4: 0.0347453661961481
    anchor@6: 0.04293784941546619
    anchor@8: 0.04883254482410848
  - anchor@2: 0.021394137991592288
    anchor@4: 0.032937654410488904
    anchor@6: 0.040361893363296986
    anchor@8: 0.04579338966868818
  runs:
  - runs/calibrate/anymal_quick/seed_0
  - runs/calibrate/anymal_quick/seed_1
  - runs/calibrate/anymal_quick/seed_2
  warmup: [25, 5]
  calibrate_config:
    train_config:
    - configs/anymal/wm.yaml
    - configs/wm/fixed32.yaml
    - configs/anymal/wm_quick.yaml
    train_overrides: []
    seeds: 3
    anchors: [2, 4, 6, 8]
    output: configs/anymal/thresholds_quick.yaml
    run_dir: runs/calibrate/anymal_quick
  versions:
    python: 3.11.7
    mopo-wm: 0.1.0
    torch: 2.13.0+cpu
    rsl-rl-lib: 6.1.0
    gymnasium: 1.4.0
    mujoco: 4.1.0
    numpy: 2.4.6
    tensordict: 0.15.7
