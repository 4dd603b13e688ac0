# ANYmal-D world model, MC Dropout p=0.1, adaptive anchor@2, sized for 2 CPU cores.
base: [wm_mc_dropout_p01.yaml, wm_quick.yaml]
run_dir: runs/wm/anymal_mc_dropout_p01_quick
