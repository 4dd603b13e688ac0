# The paper's world-model comparison (Table "results", Fig. "fixed32_anchor2") on the quick Ant data, 2 CPU cores:
# `mopo compare --config configs/ant/compare_quick.yaml` (about an hour for all 12 cells; BENCHMARKS.md).
# Needs the quick dataset (`mopo collect --config configs/ant/collect.yaml`) and configs/ant/thresholds_quick.yaml.
# Finished cells are read back, so the variants can grow: still to run are the anchor ablation
# (wm_adaptive_anchor{4,6,8}_quick.yaml), the scripted replay without uncertainty (wm_scripted_quick.yaml, after
# wm_adaptive_quick's own run) and MC Dropout p = 0.1, 0.4, 0.8 (wm_mc_dropout_p0{1,4,8}_quick.yaml).
variants:
  - configs/ant/wm_fixed32_quick.yaml    # the reference
  - configs/ant/wm_adaptive_quick.yaml   # the paper's method, anchor@2
  - configs/ant/wm_fixed8_quick.yaml
  - configs/ant/wm_rwmu_quick.yaml
seeds: 3
out: runs/compare/ant_quick
