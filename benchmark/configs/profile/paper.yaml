# paper: the paper's settings (docs/facts.md section 8), for GPUs: 4096 FPS points, 2 cm voxels,
# batch 16, 300 epochs, Adam 1e-3 (cosine for PointNet and DGCNN, in their model configs).
# The embedded dataset at ScanNet's size and density (1513 labelled scans, ~150k points each),
# and 1500 held-out test scans of new rooms (evaluation only).
profile: paper
synth: {scans: 1513, seed: 0, scale: 1.0, test_scans: 1500}
seed_everything: 0
# SLURM resources per job (`scenebench run --launcher slurm`, overridable there; they do not change
# the numbers, so run keys leave them out). A run longer than `time` minutes is requeued and resumes.
slurm: {gpus: 1, cpus: 8, mem: 64, time: 1440}
# Scenes per optimiser step. A device that holds fewer: --data.batch_size 4 (or 8) and the CLI
# accumulates the gradients of 16 / batch_size batches (benchmark/train/lightning_cli.py: accumulation).
effective_batch_size: 16
trainer:
  max_epochs: 300
  accelerator: auto
  devices: 1
  enable_progress_bar: true
data:
  data_root: data/paper
  split: rooms
  num_points: 4096
  voxel_size: 0.02
  batch_size: 16
  num_workers: 4
  augment:
    rotation: true
    scale: {low: 0.8, high: 1.25}
    translation: {max_shift: 0.2}
    jitter: {sigma: 0.01, clip: 0.05}
    dropout: {ratio: 0.125}
    cutout: {min_frac: 0.1, max_frac: 0.3, p: 0.5}
