# quick (default): every target on the embedded dataset in under 45 minutes on 2 CPU cores,
# every deep row trained well above chance. Scans at 0.3 of ScanNet's density (tens of
# thousands of points), 1024 points per scene (the paper's sparsity study shows accuracy
# saturates at 512-1024 points), 5 cm voxels instead of 2 cm, tens of epochs instead of 300.
# Layer widths and depths are the paper's: parameter counts never change with the profile.
profile: quick
synth: {scans: 600, seed: 0, scale: 0.3}
seed_everything: 0
trainer:
  max_epochs: 30
  accelerator: auto
  devices: 1
  enable_progress_bar: false
  num_sanity_val_steps: 0
data:
  data_root: data/quick
  split: rooms
  num_points: 1024
  voxel_size: 0.05
  batch_size: 16
  num_workers: 0
  augment:
    rotation: true
    scale: {low: 0.8, high: 1.25}
    translation: {max_shift: 0.2}
    jitter: {sigma: 0.01, clip: 0.05}
    dropout: {ratio: 0.125}
    cutout: {min_frac: 0.1, max_frac: 0.3, p: 0.5}
