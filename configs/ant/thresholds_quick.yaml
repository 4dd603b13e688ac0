# Frozen uncertainty thresholds for adaptive rollout truncation, written by `mopo calibrate`.
# thresholds[anchor@k]: median over the full-horizon warm-up iterations of the batch-mean epistemic
# uncertainty at forecast step k, averaged over the runs listed.
# source: the task, state layout (name: [start, stop]) and dataset they were calibrated on; train-wm
# refuses them for another task or layout. dataset_id: sha256 of the dataset's meta, lengths and end rows.
# kind: its collection config (less where and how it ran), transitions and per-dim state mean and std;
# train-wm warns when its dataset is another kind of data (worldmodel/dataset_kind.py).
# conformal (calibrated with alpha): per anchor@k the ceil((n+1)(1-alpha))-th smallest u at step k of n
# held-out rollouts at the end of warm-up; coverage: on held-out windows of other segments (conformal.py).
ensemble:
  thresholds:
    anchor@2: 0.038864263954261936
    anchor@4: 0.04024373479963591
    anchor@6: 0.03731919037333379
    anchor@8: 0.03563117414402465
  source:
    task: ant
    state_dim: 105
    state_layout:
      torso_height: [0, 1]
      torso_orientation: [1, 5]
      joint_pos: [5, 13]
      torso_lin_vel: [13, 16]
      torso_ang_vel: [16, 19]
      joint_vel: [19, 27]
      contact_forces: [27, 105]
    dataset: runs/collect/ant_quick/dataset
    dataset_rows: 102799
    dataset_id: 74a37f7c0797d49a
    kind:
      collection:
        task: ant
        num_envs: 16
        iterations: 100
        num_steps_per_env: 64
        max_segment_length: 1000
        init_at_random_ep_len: false
        ppo:
          num_learning_epochs: 5
          num_mini_batches: 4
          clip_param: 0.2
          gamma: 0.99
          lam: 0.95
          value_loss_coef: 1.0
          entropy_coef: 0.0
          learning_rate: 0.0003
          max_grad_norm: 1.0
          learning_rate_schedule: adaptive
          desired_kl: 0.01
          use_clipped_value_loss: true
        actor:
          hidden_dims: [256, 256, 128]
          activation: elu
          obs_normalization: true
          init_std: 0.5
          std_type: scalar
        critic:
          hidden_dims: [256, 256, 128]
          activation: elu
          obs_normalization: true
      transitions: 102400
      state_mean: [0.4945, 0.3749, -0.01101, 0.00991, 0.01524, -0.07224, 0.8575, 0.04628,
        -0.8259, -0.02914, -0.8806, 0.0137, 0.9063, 0.06353, -0.005196, 0.01364, -0.01186,
        0.00598, 0.02501, 0.006178, 0.05167, 0.001251, -0.04635, 0.01634, -0.04639,
        0.007455, 0.03704, -7.335e-05, -0.0006556, 0.0005569, -0.001792, -0.001707,
        0.2761, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4.379e-05, 0.0001963, 1.751e-05, 0.0004267,
        -0.000308, 0.01229, 0.01826, -0.01481, -0.003826, 0.000819, -0.0009945, 0.06887,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0002678, -0.0001262, 0.0003265, 2.393e-05,
        0.0006215, 0.01107, 0.01332, 0.01581, 0.001413, 9.57e-06, 0.0006625, 0.06583,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.000314, 0.000294, 0.0003897, -0.0005833, 0.0002933,
        0.01325, -0.01831, 0.01642, 0.00187, 0.0007014, -0.002596, 0.06717, 0.0, 0.0,
        0.0, 0.0, 0.0, 0.0, -0.0008127, 0.0001472, -0.0002863, 0.0002368, 7.95e-05,
        0.01135, -0.01221, -0.01464, 0.001983, -0.001243, 0.001615, 0.06432]
      state_std: [0.2047, 0.5003, 0.4571, 0.4702, 0.4227, 0.4114, 0.287, 0.4046, 0.2874,
        0.4066, 0.2847, 0.4093, 0.2917, 0.5971, 0.588, 0.6739, 1.34, 1.297, 1.573,
        3.786, 3.397, 3.989, 3.304, 4.234, 3.431, 3.825, 3.52, 0.3158, 0.3146, 0.06837,
        0.4431, 0.4434, 0.447, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.09433, 0.0947, 0.09191,
        0.1017, 0.1014, 0.1095, 0.2433, 0.2433, 0.2349, 0.2489, 0.2491, 0.2521, 0.0,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.09109, 0.08984, 0.0887, 0.09736, 0.09858, 0.1038,
        0.2405, 0.2398, 0.2327, 0.2438, 0.2451, 0.247, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        0.09791, 0.09769, 0.09514, 0.1048, 0.1062, 0.1132, 0.2403, 0.2408, 0.2322,
        0.2477, 0.2461, 0.2494, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.09008, 0.08853, 0.08699,
        0.0978, 0.09788, 0.105, 0.2343, 0.2344, 0.2267, 0.2417, 0.241, 0.2443]
  per_run:
  - anchor@2: 0.0334640498040244
    anchor@4: 0.03441010823007673
    anchor@6: 0.03228897356893867
    anchor@8: 0.031048908946104348
  - anchor@2: 0.046342540299519897
    anchor@4: 0.04728441499173641
    anchor@6: 0.042936438927426934
    anchor@8: 0.04065520875155926
  - anchor@2: 0.03678620175924152
    anchor@4: 0.03903668117709458
    anchor@6: 0.03673215862363577
    anchor@8: 0.035189404734410346
  runs:
  - runs/calibrate/ant_quick/seed_0
  - runs/calibrate/ant_quick/seed_1
  - runs/calibrate/ant_quick/seed_2
  warmup: [25, 5]
  calibrate_config:
    train_config:
    - configs/ant/wm.yaml
    - configs/wm/fixed32.yaml
    - configs/ant/wm_quick.yaml
    train_overrides: []
    seeds: 3
    anchors: [2, 4, 6, 8]
    alpha: null
    output: configs/ant/thresholds_quick.yaml
    run_dir: runs/calibrate/ant_quick
  versions:
    python: 3.11.7
    mopo-wm: 0.1.0
    torch: 2.13.0+cpu
    rsl-rl-lib: 6.1.0
    gymnasium: 1.4.0
    mujoco: 4.1.0
    numpy: 2.4.6
    tensordict: 0.15.7
