# DGCNN (XYZ + colour), docs/facts.md section 7: EdgeConv 64-64-128-256, k = 20 (DGCNN's paper; the
# authors' code used 40), Conv1d 1024, max + mean pooling, FC 512-256 (BN, LeakyReLU 0.2,
# dropout 0.5), FC 21; Adam 1e-3 with cosine annealing (the paper). 1.80 M / 1.81 M parameters.
model:
  class_path: models.lit.SceneClassifier
  init_args:
    backbone:
      class_path: models.dgcnn.DGCNN
      init_args: {in_channels: 3, k: 20}
    head: {hidden: [512, 256], dropout: 0.5, activation: leaky_relu}
    lr: 0.001
    scheduler: cosine
data:
  input: points
  use_color: true
