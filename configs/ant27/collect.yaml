# Quick Ant-27 collection (Ant-v5 without contact forces, the MBPO/MOPO observation; envs/tasks/ant.py, Ant27Task):
# the sizes of configs/ant/collect.yaml, 100 iterations x 16 envs x 64 steps = 102,400 transitions.
base: ../ant/collect.yaml
task: ant27
out_dir: runs/collect/ant27_quick
