# u over the informative dims (issue 23, item 4) against u over all dims, adaptive anchor@2, 3 seeds, 2 CPU cores,
# on the quick Ant-27 data (27 dims, no contact forces; held constant: whatever dims are constant there, if any).
# The informative model's thresholds are their own entry (ensemble_informative) of the robot's thresholds file:
#   mopo calibrate --config configs/ant27/calibrate_quick.yaml "train_overrides=[model.uncertainty_dims=informative]" \
#       run_dir=runs/calibrate/ant27_quick_informative
#   mopo compare --config configs/ant27/compare_informative_quick.yaml
# What the code says, not a measurement: every member predicts a held dim as its last state, so u over all D is u
# over the I informative dims times I / D; anchor@2 scales alike, and the executed rollout lengths should be the
# same (tests/worldmodel/test_uncertainty.py shows it on a linear layout with an always-zero dim).
variants:
  - name: wm_fixed32_quick    # the reference
    config: [configs/ant/wm.yaml, configs/wm/fixed32.yaml, configs/ant27/wm_quick.yaml]
  - name: wm_adaptive_quick   # u over all dims
    config: [configs/ant/wm.yaml, configs/wm/adaptive.yaml, configs/ant27/wm_quick.yaml]
  - name: wm_adaptive_informative_quick
    config: [configs/ant/wm.yaml, configs/wm/adaptive.yaml, configs/ant27/wm_quick.yaml]
    overrides: [model.uncertainty_dims=informative]
seeds: 3
out: runs/compare/ant27_informative_quick
