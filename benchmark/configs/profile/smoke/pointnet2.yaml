# smoke: PointNet++ with fewer centres and samples per ball (the paper: 512/128 centres,
# 16/32/128 and 32/64/128 samples). Layer widths unchanged: the parameter count stays 1.74 M.
model:
  init_args:
    backbone:
      init_args:
        npoint: [64, 16]
        nsample: [[8, 16, 32], [8, 16, 32]]
