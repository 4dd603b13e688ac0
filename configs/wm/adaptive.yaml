# Adaptive rollout truncation (the paper's method): after the warm-up, stop each rollout at the first forecast
# step past h_min whose batch-mean epistemic u exceeds T, T = the anchor@k threshold of the robot's threshold_file.
# The anchor ablation is this file with truncation.anchor=4, 6 or 8.
truncation:
  mode: adaptive
  anchor: 2
