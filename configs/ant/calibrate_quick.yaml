# anchor@k thresholds for the quick (2 CPU cores) configs, on the quick dataset.
base: calibrate.yaml
train_config: [configs/ant/wm.yaml, configs/wm/fixed32.yaml, configs/ant/wm_quick.yaml]
output: configs/ant/thresholds_quick.yaml
run_dir: runs/calibrate/ant_quick
