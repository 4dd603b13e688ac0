# anchor@k thresholds for the medium ANYmal-D tier, on the medium dataset (collect_medium.yaml), 3 seeds.
base: calibrate.yaml
train_config: [configs/anymal/wm.yaml, configs/wm/fixed32.yaml, configs/anymal/wm_medium.yaml]
output: configs/anymal/thresholds_medium.yaml
run_dir: runs/calibrate/anymal_medium
