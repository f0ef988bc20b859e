# quick (default): Table 1 on the embedded dataset on 2 CPU cores (results/README.md has the
# measured times), two seeds, every learning rate annealed to zero within the budget. 1200 scans at 0.1 of
# ScanNet's density (about 7k points each; about 827 training and 373 room-disjoint evaluation
# scans), 512 points per scene for every point network (the
# paper's sparsity study: PointNet++ 84.4 % at 512 points vs 87.0 at 1024 and 87.8 at 4096); the
# voxel nets see the first 2048 FPS points of a scan at 10 cm voxels instead of all points at 2 cm
# (about 1,700 sites a scene instead of 4,300: the multi-task U-Net's step 4.4 s instead of 8.1 on
# one core), validation every second epoch. 1200 scans instead of 600 at half the epochs (the same
# optimiser steps): a pilot of Table 1 at both sizes (session 12's note) gained 2 to 11 pp in every
# row at 13 % fewer run-minutes; ResNet14 xyz went 53.3 -> 60.9 -> 68.7 % at 600 / 1200 / 2400
# scans: distinct rooms, not steps, are what the locality models lack. Epochs per model (8 by default, instead of
# 300) are set by its measured cost (on one core, at batch 16) and learning curve in profile/quick/ (mapped to the models by
# configs/overlays.yaml), which also anneals every learning rate to zero (cosine): over a few
# dozen epochs a constant rate leaves the last epochs swinging by several points.
# Layer widths and depths are the paper's: parameter counts never change with the profile.
# test_scans: 1500 held-out test scans of new rooms (the generator's second draw), scored once per
# run at its best-validation checkpoint: at about 60 % accuracy one run's scan standard error is
# 1.3 pp on 1500 scans (2.5 on the 373 validation scans), below the seed spread of 1-3 pp.
profile: quick
synth: {scans: 1200, seed: 0, scale: 0.1, test_scans: 1500}
seed_everything: 0
# SLURM resources per job (`scenebench run --launcher slurm`, overridable there; they do not change
# the numbers, so run keys leave them out). A run longer than `time` minutes is requeued and resumes.
slurm: {cpus: 2, mem: 8, time: 180}
trainer:
  max_epochs: 8
  check_val_every_n_epoch: 2
  accelerator: auto
  devices: 1
  enable_progress_bar: false
  num_sanity_val_steps: 0
data:
  data_root: data/quick
  split: rooms
  num_points: 512
  voxel_num_points: 2048
  voxel_size: 0.1
  batch_size: 16
  num_workers: 0
  augment:
    rotation: true
    scale: {low: 0.8, high: 1.25}
    translation: {max_shift: 0.2}
    jitter: {sigma: 0.01, clip: 0.05}
    dropout: {ratio: 0.125}
    cutout: {min_frac: 0.1, max_frac: 0.3, p: 0.5}
