# ANYmal-D world model, fixed-8 baseline (warm-up, then 8 steps after iteration 30), sized for 2 CPU cores.
base: [wm_fixed8.yaml, wm_quick.yaml]
run_dir: runs/wm/anymal_fixed8_quick
