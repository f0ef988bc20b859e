# Table 2: per-class recall and IoU of the best model on the evaluation split, beside the
# paper's numbers (ScanNet's hidden test set). The best model is the Table 1 row with the
# highest accuracy (the paper's: the multi-task network); every deep row of Table 1 is
# evaluated, so this experiment trains nothing of its own.
name: table2
# the split's test scans (no scene type: ScanNet's hidden test set), when present, are predicted
# too and written in the benchmark's submission format
submission: true
source: table1
# Smoke (CI) evaluates two rows only, to keep `make test` short; quick and paper evaluate all nine.
rows:
  - {row: pointnet_xyz, method: PointNet, input: XYZ only}
  - {row: pointnet_color, method: PointNet, input: XYZ+colour, profiles: [quick, paper]}
  - {row: dgcnn_xyz, method: DGCNN, input: XYZ only, profiles: [quick, paper]}
  - {row: dgcnn_color, method: DGCNN, input: XYZ+colour, profiles: [quick, paper]}
  - {row: pointnet2_xyz, method: PointNet++, input: XYZ only, profiles: [quick, paper]}
  - {row: pointnet2_color, method: PointNet++, input: XYZ+colour, profiles: [quick, paper]}
  - {row: resnet14_xyz, method: ResNet14, input: XYZ only}
  - {row: resnet14_color, method: ResNet14, input: XYZ+colour, profiles: [quick, paper]}
  - {row: multitask_color, method: Multi-task, input: XYZ+colour, profiles: [quick, paper]}
evaluate:
  key: data.crop_ratio
  values: {smoke: [1.0], quick: [1.0], paper: [1.0]}
