# lambda sweep on the medium ANYmal-D world model: the paper's 5 penalties x 3 seeds of mopo_medium.yaml.
base: mopo_medium.yaml
lambdas: [0.0, 0.5, 1.0, 2.0, 5.0]
seeds: 3
final_eval_starts: 32
sweep_dir: runs/sweep/anymal_medium
