# The README's main job on 2 CPU cores (`mopo pipeline --config configs/ant/quick.yaml`): collect ~100k Ant
# transitions with PPO, train the adaptive anchor@2 world model, sweep lambda in {0, 1, 5}, evaluate in
# MuJoCo, and write runs/pipeline/ant_quick/report/.
out: runs/pipeline/ant_quick
collect: configs/ant/collect.yaml
world_model: configs/ant/wm_adaptive_quick.yaml
sweep: configs/ant/sweep_quick.yaml
