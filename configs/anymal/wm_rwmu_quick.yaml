# ANYmal-D world model, RWM-U baseline (32 steps from iteration 0, no warm-up, no bootstrap), sized for 2 CPU cores.
base: [wm_rwmu.yaml, wm_quick.yaml]
run_dir: runs/wm/anymal_rwmu_quick
