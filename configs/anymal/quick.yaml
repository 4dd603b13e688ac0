# The ANYmal-D job on 2 CPU cores (`mopo pipeline --config configs/anymal/quick.yaml`): collect ~100k ANYmal-D
# transitions with PPO (contacts and termination logged), train the adaptive anchor@2 world model and the fixed-32
# baseline beside it, sweep lambda with commands drawn in imagination, evaluate in MuJoCo, and write
# runs/pipeline/anymal_quick/report/.
# Needs configs/anymal/thresholds_quick.yaml (`mopo calibrate --config configs/anymal/calibrate_quick.yaml`).
out: runs/pipeline/anymal_quick
collect: configs/anymal/collect.yaml
world_model:
  name: wm_adaptive_quick
  config: [configs/anymal/wm.yaml, configs/wm/adaptive.yaml, configs/anymal/wm_quick.yaml]
# fixed-32 on the same data with the same seed; report.md opens with the two compared (table, figures, verdict).
baseline_world_model:
  name: wm_fixed32_quick
  config: [configs/anymal/wm.yaml, configs/wm/fixed32.yaml, configs/anymal/wm_quick.yaml]
compare_seeds: 1
sweep: configs/anymal/sweep_quick.yaml
# The two world models at once, then each sweep cell as a core frees up (the sweep's cells start once the adaptive
# model is trained, beside the baseline): one process per cell, one torch thread each, as many as the cores
# (`workers`, `cell_cpus`); the numbers are those of `backend: local` (tests/mopo/test_pipeline.py).
backend: processes
