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
    anchor@2: 0.006133776953599106
    anchor@4: 0.008594568343445038
    anchor@6: 0.009247977509706592
    anchor@8: 0.009482866182224825
  source:
    task: ant27
    state_dim: 27
    state_layout:
      torso_height: [0, 1]
      torso_orientation: [1, 5]
      joint_pos: [5, 13]
      torso_lin_vel: [13, 16]
      torso_ang_vel: [16, 19]
      joint_vel: [19, 27]
    dataset: runs/collect/ant27_quick/dataset
    dataset_rows: 102717
    dataset_id: 5a64b3b32c056245
    kind:
      collection:
        task: ant27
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
      state_mean: [0.4672, 0.3433, -0.02596, -0.02434, -0.02443, -0.08844, 0.8384,
        0.05833, -0.8817, 0.0002257, -0.8852, -0.05486, 0.9061, 0.02409, -0.007523,
        0.008258, -0.003612, 0.01138, -0.004722, 0.002958, 0.04028, 0.001493, -0.03691,
        0.00443, -0.04241, 0.002178, 0.03679]
      state_std: [0.2016, 0.4711, 0.5006, 0.4906, 0.4089, 0.4101, 0.2842, 0.4102,
        0.2891, 0.4147, 0.2884, 0.411, 0.2855, 0.5568, 0.547, 0.6194, 1.306, 1.303,
        1.453, 3.675, 3.649, 4.08, 3.368, 3.728, 3.247, 3.845, 3.537]
  per_run:
  - anchor@2: 0.005876974231796339
    anchor@4: 0.008192798763047904
    anchor@6: 0.008697756449691951
    anchor@8: 0.00886176060885191
  - anchor@2: 0.0061707500426564366
    anchor@4: 0.008681826759129763
    anchor@6: 0.009497001039562747
    anchor@8: 0.00989001538255252
  - anchor@2: 0.00635360658634454
    anchor@4: 0.008909079508157447
    anchor@6: 0.009549175039865077
    anchor@8: 0.009696822555270046
  runs:
  - runs/calibrate/ant27_quick/seed_0
  - runs/calibrate/ant27_quick/seed_1
  - runs/calibrate/ant27_quick/seed_2
  warmup: [25, 5]
  calibrate_config:
    train_config:
    - configs/ant/wm.yaml
    - configs/wm/fixed32.yaml
    - configs/ant27/wm_quick.yaml
    train_overrides: []
    seeds: 3
    anchors: [2, 4, 6, 8]
    alpha: null
    output: configs/ant27/thresholds_quick.yaml
    run_dir: runs/calibrate/ant27_quick
  versions:
    python: 3.11.7
    mopo-wm: 0.1.0
    torch: 2.13.0+cpu
    rsl-rl-lib: 6.1.0
    gymnasium: 1.4.0
    mujoco: 4.1.0
    numpy: 2.4.6
    tensordict: 0.15.7
