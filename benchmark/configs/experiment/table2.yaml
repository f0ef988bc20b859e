# Table 2: per-class recall and IoU of the best model (the multi-task network) on the
# evaluation split, beside the paper's numbers (ScanNet's hidden test set); the best model is
# Table 1's, so this experiment trains nothing of its own.
name: table2
# the split's test scans (no scene type: ScanNet's hidden test set), when present, are predicted
# too and written in the benchmark's submission format
submission: true
source: table1
rows:
  - {row: multitask_color, method: Multi-task, input: XYZ+colour}
evaluate:
  key: data.crop_ratio
  values: {smoke: [1.0], quick: [1.0], paper: [1.0]}
