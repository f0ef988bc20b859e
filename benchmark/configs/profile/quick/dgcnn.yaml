# quick: DGCNN's EdgeConvs cost k = 20 edges per point in every layer (about 6.5 GFLOP per
# 512-point scene, 16x PointNet's): 1.2 s a step at batch 16 on one core, the costliest point
# network. 8 epochs (cosine, as the paper).
trainer:
  max_epochs: 8
