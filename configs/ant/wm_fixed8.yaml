# Ant world model, fixed-8 baseline (warm-up, then 8 steps after iteration 60).
base: wm_base.yaml
schedule:
  mode: fixed
  fixed_horizon: 8
run_dir: runs/wm/ant_fixed8
