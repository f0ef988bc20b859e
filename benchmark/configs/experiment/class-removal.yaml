# Influence of individual object classes (paper section of that name): all points of one
# semantic class are removed from the evaluation scenes; Table 1's models, trained on complete
# scenes. One evaluation per class (train ids 0..19: wall .. otherfurniture).
name: class-removal
source: table1
rows:
  - {row: pointnet2_xyz, method: PointNet++, input: XYZ only}
  - {row: resnet14_color, method: ResNet14, input: XYZ+colour}
evaluate:
  key: data.remove_class
  values:
    smoke: [null, 0, 3]
    quick: [null, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
    paper: [null, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
