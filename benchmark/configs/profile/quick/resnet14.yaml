# quick: ResNet14 is cheap (0.22 s a step on one core at 10 cm voxels of 2048 points). 16 epochs,
# cosine annealing instead of the paper's constant rate, so that the last epochs settle. At the
# profile's default 8 epochs (7b31e29's from-scratch round, two seeds) the xyz row was still rising
# at its last epoch (42.6, 52.8, 60.1, 64.3 % every second epoch, seed 0; late gain 3.1 pp over the
# two seeds), against the issue's 1 pp rule; results/README.md has the rows at both settings.
model:
  init_args:
    scheduler: cosine
trainer:
  max_epochs: 16
