# lambda sweep at paper scale: 5 penalties x 3 seeds of mopo.yaml (`mopo sweep --config configs/ant/sweep.yaml`).
# The paper's grid of the dimensionless lambda (configs/README.md).
base: mopo.yaml
lambdas: [0.0, 0.5, 1.0, 2.0, 5.0]
seeds: 3
final_eval_starts: 256
sweep_dir: runs/sweep/ant
# The 15 cells as Ray tasks on a running cluster (`ray start --head`; sweep_dir on a filesystem every node shares):
# backend: ray
# ray_address: auto
# cell_cpus: 2
