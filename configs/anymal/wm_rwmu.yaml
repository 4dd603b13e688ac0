# ANYmal-D world model, RWM-U baseline (32 steps from iteration 0, no warm-up, no bootstrap).
base: wm_base.yaml
schedule:
  mode: rwmu
run_dir: runs/wm/anymal_rwmu
