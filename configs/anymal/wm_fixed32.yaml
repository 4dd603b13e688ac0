# ANYmal-D world model, fixed-32 baseline (warm-up, then 32 steps).
base: wm_base.yaml
schedule:
  mode: fixed
  fixed_horizon: 32
run_dir: runs/wm/anymal_fixed32
