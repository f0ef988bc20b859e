# quick: PointNet++ with the paper's ratio of centres to input points (512 / 128 for 4096 points)
# for the profile's 512 points: 64 / 16 centres, and half the samples per ball. Layer widths
# unchanged: the parameter count stays 1.74 M. 0.6 s a step on one core; 12 epochs annealed to
# zero by cosine instead of the paper's constant rate (the previous quick run's 12 constant-rate
# epochs left +3.8 / +10.9 pp of gain in their last quarter).
trainer:
  max_epochs: 12
model:
  init_args:
    scheduler: cosine
    backbone:
      init_args:
        npoint: [64, 16]
        nsample: [[8, 16, 64], [16, 32, 64]]
