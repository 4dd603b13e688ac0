# anchor@k thresholds at paper scale: 3 warm-up runs of fixed-32 (the warm-up is the same for every variant),
# median over the 10 full-horizon warm-up iterations, averaged over the seeds. For MC Dropout:
# train_config=[configs/ant/wm.yaml,configs/wm/mc_dropout.yaml] train_overrides=[model.dropout=0.8].
train_config: [configs/ant/wm.yaml, configs/wm/fixed32.yaml]
seeds: 3
anchors: [2, 4, 6, 8]
output: configs/ant/thresholds.yaml
run_dir: runs/calibrate/ant
