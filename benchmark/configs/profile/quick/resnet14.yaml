# quick: ResNet14 is cheap (0.22 s a step on one core at 10 cm voxels of 2048 points) and
# converged in 16 constant-rate epochs in the previous quick run (late gain -1.6 / +0.5 pp);
# cosine annealing instead of the paper's constant rate, so that the last epochs settle. At 1200
# scans (quick since session 13) it takes the profile's 8 epochs, 16's steps at 600: 60.6 / 57.9 %
# (xyz / colour, two seeds) against 53.3 / 48.4 at 600, late gain 1.6 / 0.3 pp.
model:
  init_args:
    scheduler: cosine
