# lambda sweep sized for 2 CPU cores: 3 penalties x 1 seed of mopo_quick.yaml.
# lambda is relative to the scale of u: the ensemble disagreement (per-dim variance of the heads' means in
# z-scored units, averaged over dims) of the quick Ant world model is about 2e-4 per imagined step against a
# reward of about 1 per step (measured in the quick pipeline), so lambda in {0, 1, 5} changed the reward by
# less than 0.1% and the policies alike; {0, 500, 2500} penalizes 0.1 and 0.5 per step.
base: mopo_quick.yaml
lambdas: [0.0, 500.0, 2500.0]
seeds: 1
final_eval_starts: 32
sweep_dir: runs/sweep/ant_quick
