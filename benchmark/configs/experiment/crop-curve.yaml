# The completeness study (paper section "Completeness"): accuracy vs crop ratio. Only the
# evaluation scenes are cropped (an axis-aligned box spanning the ratio of the xy extent,
# anchored at a corner, full height); the models are Table 1's, trained on complete scenes.
name: crop-curve
source: table1
rows:
  - {row: pointnet2_xyz, method: PointNet++, input: XYZ only}
  - {row: resnet14_color, method: ResNet14, input: XYZ+colour}
evaluate:
  key: data.crop_ratio
  values:
    smoke: [0.5, 1.0]
    quick: [0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
    paper: [0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
