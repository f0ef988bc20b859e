# quick: PointNet is the cheapest row (0.2 s a step at batch 16 and 512 points on one core, about
# 6 s an epoch), and its learning curve is the slowest to flatten: over 64 cosine epochs at 1024
# points it reached its best (56.0 %) at epoch 32 and stayed within 3 pp of it after (53-54 % at
# 40-64). 24 epochs at 600 scans, annealed to zero (cosine, as the paper); 12 at 1200 scans (the
# same steps): 50.9 % xyz against 49.5 at 600 (seed 0), late gain 0.8 / 0.7 pp over two seeds.
# bfloat16 autocast (models/ops/precision.py): the training step is faster where the CPU multiplies
# bfloat16 natively (`make bench`, section precision; results/README.md).
model:
  init_args:
    precision: bf16-mixed
trainer:
  max_epochs: 12
