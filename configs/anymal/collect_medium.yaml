# Medium ANYmal-D collection for 2 CPU cores (about 4.9M transitions): collect.yaml with 256 envs for 800 PPO
# iterations, long enough that the behaviour policy's velocity-tracking reward clearly rises (the curve is in
# RESULTS.md, from behaviour.jsonl's reward/track_lin_vel_xy_exp), so the data covers more of what a walking policy
# visits than the quick collection, whose PPO never learns to walk.
base: collect.yaml
num_envs: 256
iterations: 800
out_dir: runs/collect/anymal_medium
