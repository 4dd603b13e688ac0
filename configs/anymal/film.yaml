# Appendix B's qualitative rollout: the adaptive anchor@2 world model rolled out open-loop for 160 steps
# from a 32-step held-out history, posed as the robot (truth as a ghost) at h in {0, 8, 32, 96, 160}.
# `mopo film --config configs/anymal/film.yaml [world_model=runs/wm/anymal_fixed8_quick out=...]`
world_model: runs/wm/anymal_adaptive_quick
out: runs/film/anymal_adaptive_quick
horizons: [0, 8, 32, 96, 160]
video: true
