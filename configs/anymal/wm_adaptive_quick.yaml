# ANYmal-D world model, adaptive anchor@2 (the paper's method), sized for 2 CPU cores.
base: [wm_adaptive.yaml, wm_quick.yaml]
run_dir: runs/wm/anymal_adaptive_quick
