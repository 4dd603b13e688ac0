# The paper's world-model comparison (Table "results", Fig. "fixed32_anchor2") on the quick ANYmal-D data, 2 CPU
# cores: `mopo compare --config configs/anymal/compare_quick.yaml`.
# Needs the quick dataset (`mopo collect --config configs/anymal/collect.yaml`) and
# configs/anymal/thresholds_quick.yaml (`mopo calibrate --config configs/anymal/calibrate_quick.yaml`).
# Each variant stacks the robot, a truncation variant and the quick tier; its name names its cells (run folders).
# Finished cells are read back, so the variants can grow: still to run is MC Dropout (configs/wm/mc_dropout.yaml,
# p = 0.1, 0.4, 0.8 with overrides: [model.dropout=...]). The anchor ablation reads T at anchor@k (thresholds_quick).
variants:
  - name: wm_fixed32_quick    # the reference
    config: [configs/anymal/wm.yaml, configs/wm/fixed32.yaml, configs/anymal/wm_quick.yaml]
  - name: wm_adaptive_quick   # the paper's method, anchor@2
    config: [configs/anymal/wm.yaml, configs/wm/adaptive.yaml, configs/anymal/wm_quick.yaml]
  - name: wm_fixed8_quick
    config: [configs/anymal/wm.yaml, configs/wm/fixed8.yaml, configs/anymal/wm_quick.yaml]
  - name: wm_rwmu_quick
    config: [configs/anymal/wm.yaml, configs/wm/rwmu.yaml, configs/anymal/wm_quick.yaml]
  - name: wm_adaptive_a4_quick
    config: [configs/anymal/wm.yaml, configs/wm/adaptive.yaml, configs/anymal/wm_quick.yaml]
    overrides: [truncation.anchor=4]
  - name: wm_adaptive_a6_quick
    config: [configs/anymal/wm.yaml, configs/wm/adaptive.yaml, configs/anymal/wm_quick.yaml]
    overrides: [truncation.anchor=6]
  - name: wm_adaptive_a8_quick
    config: [configs/anymal/wm.yaml, configs/wm/adaptive.yaml, configs/anymal/wm_quick.yaml]
    overrides: [truncation.anchor=8]
seeds: 3
out: runs/compare/anymal_quick
