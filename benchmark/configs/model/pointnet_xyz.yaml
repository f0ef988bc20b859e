# PointNet without T-Nets (docs/facts.md section 7): 0.68 M parameters.
model:
  class_path: models.lit.SceneClassifier
  init_args:
    backbone:
      class_path: models.pointnet.PointNet
      init_args: {in_channels: 0}
    head: {hidden: [512], dropout: 0.5}
    lr: 0.001
    scheduler: cosine
data:
  input: points
  use_color: false
