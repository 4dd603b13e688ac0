# MC Dropout instead of the ensemble (one wider head, 10 dropout passes), adaptive anchor@2; p = 0.1 here, the
# ablation's other values with model.dropout=0.4 or 0.8.
model:
  kind: mc_dropout
  feedback: mean   # dropout passes are not persistent members, so they share the fed-back mean
  dropout: 0.1
  dropout_passes: 10
truncation:
  mode: adaptive
  anchor: 2
