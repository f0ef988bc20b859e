# quick: PointNeXt-S costs 0.9 s a step at batch 16 and 512 points on one core. 10 epochs (its
# recipe's cosine schedule).
trainer:
  max_epochs: 10
