# The medium ANYmal-D job, about an hour on 2 CPU cores (`mopo pipeline --config configs/anymal/medium.yaml`): a
# collection long enough that the behaviour policy's tracking reward rises, the paper's world-model size, the
# adaptive anchor@2 model and the fixed-32 baseline, the lambda sweep with 3 seeds, and the report in
# runs/pipeline/anymal_medium/report/.
# Needs configs/anymal/thresholds_medium.yaml (`mopo calibrate --config configs/anymal/calibrate_medium.yaml`,
# after `mopo collect --config configs/anymal/collect_medium.yaml`).
out: runs/pipeline/anymal_medium
collect: configs/anymal/collect_medium.yaml
world_model:
  name: wm_adaptive_medium
  config: [configs/anymal/wm.yaml, configs/wm/adaptive.yaml, configs/anymal/wm_medium.yaml]
baseline_world_model:
  name: wm_fixed32_medium
  config: [configs/anymal/wm.yaml, configs/wm/fixed32.yaml, configs/anymal/wm_medium.yaml]
compare_seeds: 1
sweep: configs/anymal/sweep_medium.yaml
