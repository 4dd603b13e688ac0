# Ant world model, scripted replay of the adaptive anchor@2 run's rollout lengths, no uncertainty gating.
base: wm_base.yaml
schedule:
  mode: scripted
  scripted_from: runs/wm/ant_adaptive
run_dir: runs/wm/ant_scripted
