# Ant world model, adaptive anchor@8.
base: wm_base.yaml
schedule:
  mode: adaptive
  anchor: 8
run_dir: runs/wm/ant_adaptive_anchor8
