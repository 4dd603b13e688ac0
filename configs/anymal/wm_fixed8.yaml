# ANYmal-D world model, fixed-8 baseline (warm-up, then 8 steps after iteration 60); the paper's film contrasts it
# with the adaptive model (Appendix B, `mopo film`).
base: wm_base.yaml
schedule:
  mode: fixed
  fixed_horizon: 8
run_dir: runs/wm/anymal_fixed8
