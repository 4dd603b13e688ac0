# Ant-27 world model, fixed-32 baseline (warm-up, then 32 steps), sized for 2 CPU cores.
base: [../ant/wm_fixed32.yaml, wm_quick.yaml]
run_dir: runs/wm/ant27_fixed32_quick
