# The paper's world-model comparison (Table "results", Fig. "fixed32_anchor2") on the quick Ant data, 2 CPU cores:
# `mopo compare --config configs/ant/compare_quick.yaml` (about an hour for all 12 cells; BENCHMARKS.md).
# Needs the quick dataset (`mopo collect --config configs/ant/collect.yaml`) and configs/ant/thresholds_quick.yaml.
# Each variant stacks the robot, a truncation variant and the quick tier; its name names its cells (run folders).
# Finished cells are read back, so the variants can grow: still to run are the anchor ablation (adaptive with
# overrides: [truncation.anchor=4]), the scripted replay (configs/wm/scripted.yaml with
# truncation.scripted_from=runs/compare/ant_quick/wm_adaptive_quick_seed<s>) and MC Dropout (configs/wm/mc_dropout.yaml).
variants:
  - name: wm_fixed32_quick    # the reference
    config: [configs/ant/wm.yaml, configs/wm/fixed32.yaml, configs/ant/wm_quick.yaml]
  - name: wm_adaptive_quick   # the paper's method, anchor@2
    config: [configs/ant/wm.yaml, configs/wm/adaptive.yaml, configs/ant/wm_quick.yaml]
  - name: wm_fixed8_quick
    config: [configs/ant/wm.yaml, configs/wm/fixed8.yaml, configs/ant/wm_quick.yaml]
  - name: wm_rwmu_quick
    config: [configs/ant/wm.yaml, configs/wm/rwmu.yaml, configs/ant/wm_quick.yaml]
seeds: 3
out: runs/compare/ant_quick
