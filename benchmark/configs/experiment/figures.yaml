# The paper's figures built from Table 1's runs and the dataset: confusion matrix and hard
# samples of the best model (the deep row with the highest accuracy), scene-type distribution
# of the split, one example scene per type.
name: figures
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
