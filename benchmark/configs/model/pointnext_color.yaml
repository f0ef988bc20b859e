# PointNeXt-S (XYZ + colour): NOT a row of the paper, a modern point backbone beside them
# (Qian et al., NeurIPS 2022; models/pointnext.py): stem 32, four stride-2 set abstractions with
# residual shortcuts (64-128-256-512), a global one, the official classifier head 512-256.
# 1.369 M parameters (the authors report 1.4 M for PointNeXt-S). Their training recipe, as far as
# the suite's trainer goes: AdamW lr 1e-3, weight decay 0.05, cosine schedule, label smoothing 0.3;
# the profile's augmentation and epochs (the authors also scale and jitter, and train 600 epochs
# on ModelNet40).
model:
  class_path: models.lit.SceneClassifier
  init_args:
    backbone:
      class_path: models.pointnext.PointNeXt
      init_args: {in_channels: 3, coord_scale: 0.25}
    head: {hidden: [512, 256], dropout: 0.5}
    optimizer: adamw
    lr: 0.001
    weight_decay: 0.05
    scheduler: cosine
    label_smoothing: 0.3
data:
  input: points
  use_color: true
