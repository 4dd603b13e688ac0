# The paper's world-model comparison (Table "results", Fig. "fixed32_anchor2") on the quick ANYmal-D data, 2 CPU
# cores: `mopo compare --config configs/anymal/compare_quick.yaml`.
# Needs the quick dataset (`mopo collect --config configs/anymal/collect.yaml`) and
# configs/anymal/thresholds_quick.yaml (`mopo calibrate --config configs/anymal/calibrate_quick.yaml`).
# Finished cells are read back, so the variants can grow: still to run is MC Dropout p = 0.1, 0.4, 0.8
# (wm_mc_dropout_p0{1,4,8}_quick.yaml); ANYmal-D has no anchor-ablation or scripted-replay configs yet.
variants:
  - configs/anymal/wm_fixed32_quick.yaml    # the reference
  - configs/anymal/wm_adaptive_quick.yaml   # the paper's method, anchor@2
  - configs/anymal/wm_fixed8_quick.yaml
  - configs/anymal/wm_rwmu_quick.yaml
seeds: 3
out: runs/compare/anymal_quick
