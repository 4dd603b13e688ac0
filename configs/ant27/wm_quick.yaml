# Size tier for 2 CPU cores on the quick Ant-27 data, stacked last after configs/ant/wm.yaml and a variant: the
# sizes of configs/ant/wm_quick.yaml with this task's dataset and thresholds.
base: ../ant/wm_quick.yaml
data:
  path: runs/collect/ant27_quick/dataset
truncation:
  threshold_file: configs/ant27/thresholds_quick.yaml   # calibrated on the quick data: calibrate_quick.yaml
