# lambda sweep sized for 2 CPU cores: the paper's 5 penalties x 1 seed of mopo_quick.yaml.
# u_ref, which makes lambda dimensionless, is recorded in each cell's run.json (configs/README.md).
base: mopo_quick.yaml
lambdas: [0.0, 0.5, 1.0, 2.0, 5.0]
seeds: 1
final_eval_starts: 32
sweep_dir: runs/sweep/ant_quick
