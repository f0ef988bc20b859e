# Sparse ResNet14 (XYZ only), docs/facts.md section 7: conv k5 s2 -> 64, pool, four BasicBlock stages
# 64/128/256/512 (stride 2), conv k3 s3, global average pooling, linear 512 -> 21. Input: one
# random point per voxel (the profile's data.voxel_size; the paper: 2 cm). Adam 1e-3, constant.
# 21.4 M / 21.5 M parameters.
model:
  class_path: models.lit.SceneClassifier
  init_args:
    backbone:
      class_path: models.resnet14.ResNet14
      init_args: {in_channels: 0}
    head: {hidden: [], dropout: 0.0}
    lr: 0.001
    scheduler: none
data:
  input: voxels
  use_color: false
