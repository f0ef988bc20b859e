# quick: PointNet is the cheapest row (about 7 s an epoch at 512 points on one core), and its
# learning curve is the slowest to flatten: over 64 cosine epochs at 1024 points it reached its
# best (56.0 %) at epoch 32 and stayed within 3 pp of it after (53-54 % at 40-64). 32 epochs.
trainer:
  max_epochs: 32
