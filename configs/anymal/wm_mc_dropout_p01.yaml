# ANYmal-D world model, MC Dropout p=0.1 (one wider head, 10 passes), adaptive anchor@2.
base: wm_base.yaml
model:
  kind: mc_dropout
  feedback: mean   # dropout passes are not persistent members, so they share the fed-back mean
  dropout: 0.1
  dropout_passes: 10
schedule:
  mode: adaptive
  anchor: 2
run_dir: runs/wm/anymal_mc_dropout_p01
