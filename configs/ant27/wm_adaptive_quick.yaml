# Ant-27 world model, adaptive anchor@2 (the paper's method), sized for 2 CPU cores.
base: [../ant/wm_adaptive.yaml, wm_quick.yaml]
run_dir: runs/wm/ant27_adaptive_quick
