# quick: PointNet is the cheapest row (0.2 s a step at batch 16 and 512 points on one core, about
# 6 s an epoch), and its learning curve is the slowest to flatten: over 64 cosine epochs at 1024
# points it reached its best (56.0 %) at epoch 32 and stayed within 3 pp of it after (53-54 % at
# 40-64). 24 epochs, annealed to zero (cosine, as the paper).
trainer:
  max_epochs: 24
