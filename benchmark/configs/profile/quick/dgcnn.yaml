# quick: DGCNN on 512 points instead of the profile's 1024, and 12 epochs. Its EdgeConvs cost
# k = 20 edges per point in every layer (about 13 GFLOP per 1024-point scene, 16x PointNet's):
# 50 s per epoch at 512 points on one core. The sparsity study shows accuracy close to
# saturation at 512 points. Layer widths unchanged (1.80 M parameters).
trainer:
  max_epochs: 12
data:
  num_points: 512
