# Ant world model, adaptive anchor@6.
base: wm_base.yaml
schedule:
  mode: adaptive
  anchor: 6
run_dir: runs/wm/ant_adaptive_anchor6
