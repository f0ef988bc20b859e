# quick: PointNet is the cheapest row (0.2 s a step at batch 16 and 512 points on one core, about
# 6 s an epoch), and its learning curve is the slowest to flatten: over 64 cosine epochs at 1024
# points and 600 scans it reached its best (56.0 %) at epoch 32 and stayed within 3 pp of it after
# (53-54 % at 40-64). 24 epochs at 1200 scans, annealed to zero (cosine, as the paper): at 12
# (7b31e29's from-scratch round, two seeds) the colour row still gained 2.3 pp over its last
# quarter (xyz 0.8), against the issue's 1 pp rule; results/README.md has the rows at both settings.
# bfloat16 autocast (models/ops/precision.py): the training step is faster where the CPU multiplies
# bfloat16 natively (`make bench`, section precision; results/README.md).
# The doubling pilot of issue 57 (perf/configs/pilot57_doubling.yaml: seed 0, best validation,
# against results/quick at commit 8727846) and its epoch rule, pinned before the second round's
# numbers (`python -m perf.budget --profile quick` projects the budgets):
# 24 -> 48 epochs gained 3.8 / 2.1 pp (xyz / colour: 59.2 / 60.6 %); the rule took that doubling
# (2.9 pp for 0.2 h of `make all-results`, the most a hour), so 48; whether 48 is converged is the doubling test's
# (make convergence: 96) to say.
model:
  init_args:
    precision: bf16-mixed
trainer:
  max_epochs: 48
