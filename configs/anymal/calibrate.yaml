# anchor@k thresholds at paper scale: 3 warm-up runs of the fixed-32 config (the warm-up is the same for
# every schedule), median over the 10 full-horizon warm-up iterations, averaged over the seeds.
# For MC Dropout pass train_config=configs/anymal/wm_mc_dropout_p08.yaml.
train_config: configs/anymal/wm_fixed32.yaml
seeds: 3
anchors: [2, 4, 6, 8]
output: configs/anymal/thresholds.yaml
run_dir: runs/calibrate/anymal
