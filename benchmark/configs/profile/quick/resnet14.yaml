# quick: ResNet14 is cheap (0.22 s a step on one core at 10 cm voxels of 2048 points). 16 epochs,
# cosine annealing instead of the paper's constant rate, so that the last epochs settle. At the
# profile's default 8 epochs (7b31e29's from-scratch round, two seeds) the xyz row was still rising
# at its last epoch (42.6, 52.8, 60.1, 64.3 % every second epoch, seed 0; late gain 3.1 pp over the
# two seeds), against the issue's 1 pp rule; results/README.md has the rows at both settings.
# The doubling pilot of issue 57 (perf/configs/pilot57_doubling.yaml: seed 0, best validation,
# against results/quick at commit 8727846) and its epoch rule, pinned before the second round's
# numbers (`python -m perf.budget --profile quick` projects the budgets):
# 16 -> 32 epochs gained 4.8 / 5.1 pp (xyz / colour: 74.8 / 69.4 %), 32 -> 64 another 5.1 / 3.2
# (79.9 / 72.7 %); the rule took both (0.4 and 0.8 h of `make all-results`), so 64; not shown
# converged: the doubling test (128) says.
model:
  init_args:
    scheduler: cosine
trainer:
  max_epochs: 64
