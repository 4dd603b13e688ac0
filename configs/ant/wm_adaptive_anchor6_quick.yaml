# Ant world model, adaptive anchor@6, sized for 2 CPU cores.
base: [wm_adaptive_anchor6.yaml, wm_quick.yaml]
run_dir: runs/wm/ant_adaptive_anchor6_quick
