# anchor@k thresholds for the quick Ant-27 configs, on the quick Ant-27 dataset (3 warm-up runs of fixed-32).
base: ../ant/calibrate.yaml
train_config: [configs/ant/wm.yaml, configs/wm/fixed32.yaml, configs/ant27/wm_quick.yaml]
output: configs/ant27/thresholds_quick.yaml
run_dir: runs/calibrate/ant27_quick
