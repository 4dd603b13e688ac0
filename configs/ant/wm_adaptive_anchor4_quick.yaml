# Ant world model, adaptive anchor@4, sized for 2 CPU cores.
base: [wm_adaptive_anchor4.yaml, wm_quick.yaml]
run_dir: runs/wm/ant_adaptive_anchor4_quick
