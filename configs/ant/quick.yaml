# The README's main job on 2 CPU cores (`mopo pipeline --config configs/ant/quick.yaml`): collect ~100k Ant
# transitions with PPO, train the adaptive anchor@2 world model and the fixed-32 baseline beside it, sweep lambda
# in {0, 0.5, 1, 2, 5}, evaluate in MuJoCo, and write runs/pipeline/ant_quick/report/.
out: runs/pipeline/ant_quick
collect: configs/ant/collect.yaml
world_model:
  name: wm_adaptive_quick
  config: [configs/ant/wm.yaml, configs/wm/adaptive.yaml, configs/ant/wm_quick.yaml]
# fixed-32 on the same data with the same seed; report.md opens with the two compared (table, figures, verdict).
baseline_world_model:
  name: wm_fixed32_quick
  config: [configs/ant/wm.yaml, configs/wm/fixed32.yaml, configs/ant/wm_quick.yaml]
compare_seeds: 1
sweep: configs/ant/sweep_quick.yaml
# The two world models at once, then each sweep cell as a core frees up (the sweep's cells start once the adaptive
# model is trained, beside the baseline): one process per cell, one torch thread each, as many as the cores
# (`workers`, `cell_cpus`); the numbers are those of `backend: local` (tests/mopo/test_pipeline.py).
backend: processes
