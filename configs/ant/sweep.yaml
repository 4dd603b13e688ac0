# lambda sweep at paper scale: 5 penalties x 3 seeds of mopo.yaml (`mopo sweep --config configs/ant/sweep.yaml`).
# lambda is relative to the scale of u (per-dim variance of the heads' means in z-scored units): measure u
# with a lambda = 0 run first (it is logged as imagination/uncertainty); the quick Ant model gives about 2e-4 per
# step against rewards of about 1, where {0, 0.5, 1, 2, 5} would barely change the reward (sweep_quick.yaml).
base: mopo.yaml
lambdas: [0.0, 0.5, 1.0, 2.0, 5.0]
seeds: 3
final_eval_starts: 256
sweep_dir: runs/sweep/ant
