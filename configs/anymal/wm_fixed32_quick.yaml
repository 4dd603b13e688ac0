# ANYmal-D world model, fixed-32 baseline (warm-up, then 32 steps), sized for 2 CPU cores.
base: [wm_fixed32.yaml, wm_quick.yaml]
run_dir: runs/wm/anymal_fixed32_quick
