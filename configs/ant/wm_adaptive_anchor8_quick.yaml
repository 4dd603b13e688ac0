# Ant world model, adaptive anchor@8, sized for 2 CPU cores.
base: [wm_adaptive_anchor8.yaml, wm_quick.yaml]
run_dir: runs/wm/ant_adaptive_anchor8_quick
