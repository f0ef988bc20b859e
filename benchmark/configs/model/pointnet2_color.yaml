# PointNet++ MSG (XYZ + colour), docs/facts.md section 7: SA1 512 centres (radii 0.1/0.2/0.4, 16/32/128
# samples), SA2 128 centres (0.2/0.4/0.8, 32/64/128), SA3 group-all; FC 512-256 (BN, dropout
# 0.5), FC 21. Coordinates are multiplied by 0.25 as in the authors' code, so the radii are
# 0.4 .. 3.2 m. Adam 1e-3, constant (the paper anneals only PointNet and DGCNN). 1.74 M parameters.
model:
  class_path: models.lit.SceneClassifier
  init_args:
    backbone:
      class_path: models.pointnet2.PointNet2
      init_args: {in_channels: 3, coord_scale: 0.25}
    head: {hidden: [512, 256], dropout: 0.5}
    lr: 0.001
    scheduler: none
data:
  input: points
  use_color: true
