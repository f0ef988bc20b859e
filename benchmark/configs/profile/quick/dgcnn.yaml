# quick: DGCNN on 512 points instead of the profile's 1024. Its EdgeConvs cost k = 20 edges per
# point in every layer (about 13 GFLOP per 1024-point scene, 16x PointNet's), and the sparsity
# study shows accuracy close to saturation at 512 points. Layer widths unchanged (1.80 M).
data:
  num_points: 512
