# The world-model comparison on the quick Ant-27 data (Ant-v5 without the 78 contact-force dims, the state of
# MBPO and MOPO), 2 CPU cores: `mopo compare --config configs/ant27/compare_quick.yaml`. Needs the quick Ant-27
# dataset (`mopo collect --config configs/ant27/collect.yaml`) and configs/ant27/thresholds_quick.yaml
# (`mopo calibrate --config configs/ant27/calibrate_quick.yaml`). Results: RESULTS.md.
variants:
  - name: wm_fixed32_quick    # the reference
    config: [configs/ant/wm.yaml, configs/wm/fixed32.yaml, configs/ant27/wm_quick.yaml]
  - name: wm_adaptive_quick   # the paper's method, anchor@2
    config: [configs/ant/wm.yaml, configs/wm/adaptive.yaml, configs/ant27/wm_quick.yaml]
seeds: 3
out: runs/compare/ant27_quick
