# Ant world model, adaptive anchor@4.
base: wm_base.yaml
schedule:
  mode: adaptive
  anchor: 4
run_dir: runs/wm/ant_adaptive_anchor4
