# lambda sweep at paper scale: 5 penalties x 3 seeds of mopo.yaml (`mopo sweep --config configs/ant/sweep.yaml`).
# The paper's grid: lambda is dimensionless (penalty lambda * u / u_ref, imagination.penalty: normalized), so
# lambda = 1 costs one reward unit per step at the world model's calibrated uncertainty u_ref.
base: mopo.yaml
lambdas: [0.0, 0.5, 1.0, 2.0, 5.0]
seeds: 3
final_eval_starts: 256
sweep_dir: runs/sweep/ant
