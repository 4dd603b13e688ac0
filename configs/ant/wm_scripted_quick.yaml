# Ant world model, scripted replay of the adaptive anchor@2 run's rollout lengths, no uncertainty gating, sized for 2 CPU cores.
base: [wm_scripted.yaml, wm_quick.yaml]
run_dir: runs/wm/ant_scripted_quick
schedule:
  scripted_from: runs/wm/ant_adaptive_quick
