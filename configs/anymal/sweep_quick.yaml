# lambda sweep sized for 2 CPU cores: the paper's 5 penalties x 1 seed of mopo_quick.yaml.
base: mopo_quick.yaml
lambdas: [0.0, 0.5, 1.0, 2.0, 5.0]
seeds: 1
final_eval_starts: 32
sweep_dir: runs/sweep/anymal_quick
