# ANYmal-D world model, adaptive anchor@2 (the paper's method).
base: wm_base.yaml
schedule:
  mode: adaptive
  anchor: 2
run_dir: runs/wm/anymal_adaptive
