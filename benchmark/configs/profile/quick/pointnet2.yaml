# quick: PointNet++ with a quarter of the paper's centres (128 / 32 for 1024 input points, the
# paper's ratio 512 / 128 for 4096) and half the samples per ball. Layer widths unchanged: the
# parameter count stays 1.74 M; the cost per scene drops about 16x. 12 epochs: still about as
# costly per epoch as DGCNN on 512 points.
trainer:
  max_epochs: 12
model:
  init_args:
    backbone:
      init_args:
        npoint: [128, 32]
        nsample: [[8, 16, 64], [16, 32, 64]]
