# The conformal threshold against anchor@2 (issue 23, item 3) on the quick ANYmal-D data, 2 CPU cores, 3 seeds:
#   mopo calibrate --config configs/anymal/calibrate_quick.yaml alpha=0.1   # adds the conformal entry (resumes the
#                                                                           # warm-up runs where they are kept)
#   mopo compare --config configs/anymal/compare_conformal_quick.yaml
# All 9 cells train here with today's code (the fixed-32 reference and anchor@2 too), so the pairs by seed are run
# alike; results go to RESULTS.md only once measured.
variants:
  - name: wm_fixed32_quick    # the reference
    config: [configs/anymal/wm.yaml, configs/wm/fixed32.yaml, configs/anymal/wm_quick.yaml]
  - name: wm_adaptive_quick   # anchor@2, the paper's method
    config: [configs/anymal/wm.yaml, configs/wm/adaptive.yaml, configs/anymal/wm_quick.yaml]
  - name: wm_conformal_quick  # conformal alpha = 0.1 at step 2
    config: [configs/anymal/wm.yaml, configs/wm/conformal.yaml, configs/anymal/wm_quick.yaml]
seeds: 3
out: runs/compare/anymal_conformal_quick
