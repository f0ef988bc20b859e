# quick: ResNet14 is cheap (0.22 s a step on one core at 10 cm voxels of 2048 points) and
# converged in 16 constant-rate epochs in the previous quick run (late gain -1.6 / +0.5 pp);
# cosine annealing instead of the paper's constant rate, so that the last epochs settle.
model:
  init_args:
    scheduler: cosine
