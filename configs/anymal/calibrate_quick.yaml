# anchor@k thresholds for the quick (2 CPU cores) ANYmal-D configs, on the quick dataset (collect.yaml).
base: calibrate.yaml
train_config: [configs/anymal/wm.yaml, configs/wm/fixed32.yaml, configs/anymal/wm_quick.yaml]
output: configs/anymal/thresholds_quick.yaml
run_dir: runs/calibrate/anymal_quick
