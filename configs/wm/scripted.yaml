# Scripted replay without uncertainty gating: the rollout lengths an adaptive run executed, iteration by iteration.
# Name that run: truncation.scripted_from=runs/wm/ant_adaptive_quick (same robot, tier and seed).
truncation:
  mode: scripted
